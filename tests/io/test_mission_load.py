"""The mission loader on valid and edge-case input: marks, units, YAML features, file handling."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pipebot.errors import MissionError
from pipebot.io import mission_file
from pipebot.io.mission_file import (
    format_path,
    load_mission,
    load_mission_text,
    parse_path,
    parse_yaml,
    plan_loaded,
)
from pipebot.units import M_PER_IN

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"
BAD = ROOT / "tests" / "data" / "bad"

SMALL = """\
schema_version: 1
name: small
route:
  - type: straight
    length_m: 4.0
    diameter_in: 12
  - {type: bend, angle_deg: 90, direction: left}
  - type: straight
    length_m: 2.5
  - type: end
"""


def _pos(text: str, needle: str, occurrence: int = 0) -> tuple[int, int]:
    """1-based (line, column) of the start of ``needle`` in ``text``."""
    at = -1
    for _ in range(occurrence + 1):
        at = text.index(needle, at + 1)
    before = text[:at]
    return before.count("\n") + 1, at - (before.rfind("\n") + 1) + 1


def _issues(text: str) -> list:
    with pytest.raises(MissionError) as exc:
        plan_loaded(load_mission_text(text, "m.yaml"))
    return exc.value.issues


@pytest.mark.parametrize("path", ["route[2].angle_deg", "robot.motor.gear_ratio", "a", "x[0][3].y"])
def test_path_round_trip(path):
    assert format_path(parse_path(path)) == path


def test_marks_point_at_keys_and_values():
    loaded = load_mission_text(SMALL, "m.yaml")
    marks = loaded.marks
    assert marks.keys[("route", 0, "length_m")] == _pos(SMALL, "length_m")
    assert marks.values[("route", 0, "length_m")] == _pos(SMALL, "4.0")
    assert marks.values[("route", 1, "angle_deg")] == _pos(SMALL, "90")  # in a flow mapping
    assert marks.raw[("route", 1, "direction")] == "'left'"
    assert marks.at(("route", 1, "radius_d")) == marks.values[("route", 1)]  # default: the piece
    assert marks.at(("controller", "speed_m_per_s")) == (1, 1)  # whole section defaulted


def test_inches_are_converted_to_metres():
    plan = plan_loaded(load_mission_text(SMALL, "m.yaml"))
    assert plan.mission.route[0].inner_diameter_m == pytest.approx(12 * M_PER_IN)
    assert plan.route.segments[0].diameter_start_m == pytest.approx(0.3048)


def test_merge_keys_give_the_same_mission_as_written_out():
    merged = """\
schema_version: 1
name: small
route:
  - &pipe {type: straight, length_m: 4.0, diameter_in: 12}
  - {type: bend, angle_deg: 90, direction: left}
  - <<: *pipe
    length_m: 2.5
  - type: end
"""
    plain = SMALL.replace("  - type: straight\n    length_m: 2.5\n",
                          "  - {type: straight, length_m: 2.5, diameter_in: 12}\n")
    assert load_mission_text(merged).mission == load_mission_text(plain).mission
    # the explicit key wins over the merged one, and is located where it is written
    marks = load_mission_text(merged).marks
    assert marks.values[("route", 2, "length_m")] == _pos(merged, "2.5")
    assert marks.values[("route", 2, "diameter_in")] == _pos(merged, "12}")


def test_fast_and_pure_yaml_parsers_give_the_same_data_and_marks(monkeypatch):
    texts = [p.read_text(encoding="utf-8") for p in sorted(MISSIONS.glob("*.yaml"))]
    texts += [SMALL, "a: 'é'\nb: [1, {c: \"x\"}]\n"]
    results = []
    for loader in (mission_file._FAST_LOADER, yaml.SafeLoader):
        monkeypatch.setattr(mission_file, "_FAST_LOADER", loader)
        results.append([parse_yaml(t, "m.yaml") for t in texts])
    for (d1, m1), (d2, m2) in zip(*results, strict=True):
        assert d1 == d2
        assert (m1.values, m1.keys, m1.raw) == (m2.values, m2.keys, m2.raw)


def test_yaml_yes_is_text_where_text_is_expected():
    loaded = load_mission_text(SMALL.replace("name: small", "name: 'yes'"))
    assert loaded.mission.name == "yes"


def test_yes_where_a_number_is_expected_is_an_error_not_1():
    issues = _issues(SMALL.replace("length_m: 2.5", "length_m: on"))
    assert [i.format() for i in issues] == [
        "m.yaml:9:15: error: route[2].length_m: must be a number, not true/false (got on)"]


def test_errors_from_yaml_and_from_validation_come_together():
    text = SMALL.replace("name: small", "name: small\nname: again").replace(
        "angle_deg: 90", "angle_deg: 900")
    paths = [i.path for i in _issues(text)]
    assert paths == ["name", "route[1].angle_deg"]


def test_unknown_field_lists_the_fields_of_that_piece():
    text = SMALL.replace("direction: left}", "direction: left, pitch_deg: 3}")
    (issue,) = _issues(text)
    assert issue.message == "unknown field (a bend takes: angle_deg, radius_d, direction)"
    assert (issue.line, issue.column) == _pos(text, "pitch_deg")


def test_warnings_are_located_and_name_defaults():
    plan = plan_loaded(load_mission_text(SMALL, "m.yaml"))
    medium = [w for w in plan.warnings if w.path == "sensors.medium"]
    for w in medium:  # the default medium is water, the default ranger an in-air HC-SR04
        assert w.severity == "warning" and w.file == "m.yaml"
        assert "not in the file, so the default water applies" in w.message


def test_planning_issue_under_a_given_key_has_no_default_note():
    text = SMALL + "controller:\n  standoff_m: 30\n"
    (issue,) = _issues(text)
    assert issue.path == "controller.standoff_m"
    assert (issue.line, issue.column) == _pos(text, "30")
    assert "default" not in issue.message


@pytest.mark.parametrize("text,needle", [
    ("a: &x [*x]\n", "a loop"),
    ("a: !!float abc\n", "cannot read 'abc' as !!float"),
    ("a: !!int 12x\n", "cannot read '12x' as !!int"),
    ("a: !!bool maybe\n", "cannot read 'maybe' as !!bool"),
    ("a: !!timestamp soon\n", "cannot read 'soon' as !!timestamp"),
    ("a: !custom 3\n", "unsupported YAML tag '!custom'"),
    ("a: !!set {x, y}\n", "unsupported YAML tag '!!set'"),
    ("a: 1\n---\nb: 2\n", "more than one YAML document"),
    ("a: &x 1\nb: &x 2\n", "the anchor '&x' is defined twice (first on line 1)"),
    ("a: *nowhere\n", "the alias '*nowhere' names no anchor"),
    ("a: \x07\n", "control character #x0007"),
    ("a: @b\n", "'@' cannot start a value; put the value in quotes"),
    ("? [a, b]\n: 1\n", "a key must be a plain name (got a list)"),
])
def test_unusual_yaml_is_a_located_mission_error(text, needle):
    with pytest.raises(MissionError) as exc:
        load_mission_text(text, "m.yaml")
    assert any(needle in i.message for i in exc.value.issues), exc.value.render()
    assert all(i.line >= 1 for i in exc.value.issues)


def test_alias_expansion_is_bounded():
    text = "a: &a [" + ", ".join(["1"] * 100) + "]\n"
    text += "b: &b [" + ", ".join(["*a"] * 100) + "]\n"
    text += "c: [" + ", ".join(["*b"] * 100) + "]\n"  # a million values once expanded
    with pytest.raises(MissionError, match="too large"):
        load_mission_text(text)


def test_deep_nesting_is_a_mission_error():
    with pytest.raises(MissionError, match="nested too deeply"):
        load_mission_text("a: " + "[" * 500 + "]" * 500)


def test_files_that_cannot_be_read(tmp_path):
    with pytest.raises(MissionError, match="no such file"):
        load_mission(tmp_path / "missing.yaml")
    with pytest.raises(MissionError, match="is a directory"):
        load_mission(tmp_path)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"name: \xff\xfe\x00")
    with pytest.raises(MissionError, match="not a text file in UTF-8"):
        load_mission(binary)


def test_the_file_name_is_the_path_given(tmp_path):
    p = tmp_path / "m.yaml"
    text = SMALL.replace("angle_deg: 90", "angle_deg: -90")
    p.write_text(text, encoding="utf-8")
    with pytest.raises(MissionError) as exc:
        load_mission(p)
    line, col = _pos(text, "-90")
    assert exc.value.render().splitlines() == [
        f"{p}:{line}:{col}: error: route[1].angle_deg: must be > 0 (got -90)", "1 error"]


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_missions_load_with_their_source(path):
    loaded = load_mission(path)
    assert loaded.file == str(path)
    assert loaded.text == path.read_text(encoding="utf-8")
    assert loaded.data["name"] == loaded.mission.name


DOC = ROOT / "docs" / "mission-format.md"


def _doc_missions() -> list[str]:
    import re

    text = DOC.read_text(encoding="utf-8")
    return re.findall(r"<!-- full mission: tested -->\n```yaml\n(.*?)```", text, re.S)


def test_the_documented_examples_load_and_plan():
    blocks = _doc_missions()
    assert len(blocks) == 2
    kinds = []
    for block in blocks:
        plan = plan_loaded(load_mission_text(block, "doc.yaml"))
        kinds.append([(e.type.value, e.action.value) for e in plan.route.ct])
    # what the page says about them
    assert kinds[0] == [("bend", "turn_left"), ("tee", "turn_right"), ("cross", "straight"),
                        ("reducer", "straight"), ("end", "stop")]
    assert kinds[1] == [("tee", "straight"), ("bend", "turn_right"), ("end", "stop")]


def test_whole_number_ids_are_read_as_text():
    text = """\
schema_version: 1
name: numbered
network:
  nodes:
    - {id: 1, position_m: [0, 0, 0]}
    - {id: 2, position_m: [20, 0, 0]}
  pipes:
    - {id: 10, start: 1, end: 2, diameter_m: 0.3}
  start: 1
  goal: 2
"""
    plan = plan_loaded(load_mission_text(text))
    assert plan.path_pipes == ("10",)
    assert plan.mission.network.start == "1"
    # but YAML's booleans are not ids
    (issue,) = _issues(text.replace("goal: 2", "goal: no"))
    assert issue.format() == ("m.yaml:10:9: error: network.goal: must be text; put it in quotes "
                              "to use it as text (got no)")

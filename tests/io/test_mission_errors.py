"""Golden bad-input tests: each mission under tests/data/bad/ with its exact expected messages.

``NAME.yaml`` is a mission with one kind of mistake (its first line says which); ``NAME.expected``
holds the exact error lines, one per error, as the loader and planner print them (the file name
in them is the bare ``NAME.yaml``). The count line is checked separately.

To rewrite the expected files after an intended change of wording, run
``PIPEBOT_REGEN_GOLDEN=1 pytest tests/io/test_mission_errors.py`` and review the diff.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipebot.errors import MissionError
from pipebot.io.mission_file import load_mission_text, plan_loaded

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"
CASES = sorted(p.stem for p in BAD.glob("*.yaml"))
REGEN = os.environ.get("PIPEBOT_REGEN_GOLDEN") == "1"
LINE_RE = re.compile(r"^(?P<file>[^:]+):(?P<line>\d+):(?P<col>\d+): error: (?P<rest>.+)$")


def _errors(name: str) -> MissionError:
    path = BAD / f"{name}.yaml"
    with pytest.raises(MissionError) as exc:
        plan_loaded(load_mission_text(path.read_text(encoding="utf-8"), path.name))
    return exc.value


def test_there_are_at_least_25_golden_mistakes():
    assert len(CASES) >= 25
    for name in CASES:
        assert (BAD / f"{name}.expected").exists() or REGEN, f"{name}.expected is missing"


@pytest.mark.parametrize("name", CASES)
def test_golden_messages(name):
    err = _errors(name)
    got = [i.format() for i in err.issues]
    expected_file = BAD / f"{name}.expected"
    if REGEN:
        expected_file.write_text("\n".join(got) + "\n", encoding="utf-8")
    expected = expected_file.read_text(encoding="utf-8").splitlines()
    assert got == expected
    n = len(got)
    assert err.render().splitlines() == got + [f"{n} error{'s' if n != 1 else ''}"]


@pytest.mark.parametrize("name", CASES)
def test_golden_messages_are_sorted_and_located(name):
    """Every message has file:line:col inside the file, lines in order, and no Python jargon."""
    err = _errors(name)
    text = (BAD / f"{name}.yaml").read_text(encoding="utf-8")
    n_lines = max(1, len(text.splitlines()))
    keys = [(i.line, i.column) for i in err.issues]
    assert keys == sorted(keys)
    for issue in err.issues:
        line = issue.format()
        m = LINE_RE.match(line)
        assert m, line
        assert m["file"] == f"{name}.yaml"
        assert 1 <= issue.line <= n_lines and issue.column >= 1
        for jargon in ("Input should", "pydantic", "Traceback", "NoneType", "<class", "Value error",
                       "validation error", "\\n", "<unicode string>", "[type="):
            assert jargon not in line, line


def _value_at(text: str, line: int, col: int) -> str:
    return text.splitlines()[line - 1][col - 1:]


@pytest.mark.parametrize("name", CASES)
def test_got_value_is_what_the_file_says_at_that_place(name):
    """For a scalar '(got X)', the file has X at the reported line and column."""
    err = _errors(name)
    text = (BAD / f"{name}.yaml").read_text(encoding="utf-8")
    for issue in err.issues:
        m = re.search(r"\(got ([^;)]+)[;)]", issue.message)
        if not m or m.group(1).startswith(("a ", "an ", "nothing", "[")):
            continue
        written = m.group(1)
        if written.startswith("'") and written.endswith("'"):
            written = written[1:-1]
        elif " " in written:
            continue  # a description of several values, not one value as written
        assert _value_at(text, issue.line, issue.column).startswith(written), issue.format()


def test_unknown_node_is_located_at_the_pipe_end_that_names_it():
    err = _errors("network-unknown-node")
    text = (BAD / "network-unknown-node.yaml").read_text(encoding="utf-8")
    by_path = {i.path: i for i in err.issues}
    start = by_path["network.pipes[1].start"]
    end = by_path["network.pipes[2].end"]
    goal = by_path["network.goal"]
    assert _value_at(text, start.line, start.column).startswith("BB")
    assert "did you mean 'B'?" in start.message
    assert _value_at(text, end.line, end.column) == "D"
    assert _value_at(text, goal.line, goal.column) == "Z"


def test_duplicate_key_is_located_at_the_second_key():
    err = _errors("yaml-duplicate-key")
    text = (BAD / "yaml-duplicate-key.yaml").read_text(encoding="utf-8")
    first = text.splitlines().index("    length_m: 5.0") + 1
    dup = next(i for i in err.issues if i.path == "route[0].length_m")
    assert _value_at(text, dup.line, dup.column) == "length_m: 50.0"
    assert f"first given on line {first}" in dup.message


def test_diameter_issue_is_reported_under_the_key_the_file_uses():
    err = _errors("diameter-change-without-reducer")
    (issue,) = err.issues
    assert issue.path == "route[1].diameter_in"
    text = (BAD / "diameter-change-without-reducer.yaml").read_text(encoding="utf-8")
    assert _value_at(text, issue.line, issue.column) == "10"


def test_all_independent_errors_are_reported_at_once():
    err = _errors("many-errors")
    paths = [i.path for i in err.issues]
    assert paths == ["route[0].colour", "route[1].direction", "route[1].radius_d",
                     "route[2].length_m", "robot.wheel_radus_m", "controller.speed_m_per_s"]


runner = CliRunner()


@pytest.mark.parametrize("name", ["out-of-range", "yaml-tab-indent", "network-unknown-node",
                                  "empty-file", "standoff-longer-than-route"])
def test_cli_prints_the_golden_lines_exits_2_without_traceback(name, monkeypatch):
    from pipebot.cli import app

    monkeypatch.chdir(BAD)
    res = runner.invoke(app, ["plan", f"{name}.yaml"])
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    expected = (BAD / f"{name}.expected").read_text(encoding="utf-8").splitlines()
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    n = len(expected)
    assert lines == expected + [f"{n} error{'s' if n != 1 else ''}"]


def test_documented_messages_are_the_golden_ones():
    """Every example message in docs/mission-format.md is a line of its golden file."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "mission-format.md").read_text("utf-8")
    examples = [ln for ln in doc.splitlines() if LINE_RE.match(ln) and ln.split(":")[0][:-5] in CASES]
    assert len(examples) >= 15
    for line in examples:
        name = line.split(":")[0][: -len(".yaml")]
        assert line in (BAD / f"{name}.expected").read_text("utf-8").splitlines(), line

"""`pipebot export-map`: files written, overwrite refusal, --force, bad options, exit codes."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import zlib

import pytest
from typer.testing import CliRunner

import pipebot.cli.export  # noqa: F401  (registers the command)
from pipebot.cli.app import app
from pipebot.io.firmware import parse_bin, parse_json

runner = CliRunner()

MISSION = """\
schema_version: 1
name: cli-map
route:
  - {type: straight, length_m: 2.0, diameter_in: 13.124}
  - {type: bend, angle_deg: 90, radius_d: 1.5, direction: left}
  - {type: straight, length_m: 1.0}
  - {type: tee, exit: branch, branch_side: right}
  - {type: straight, length_m: 1.5}
  - {type: reducer, diameter_m: 0.25}
  - {type: straight, length_m: 1.0}
  - {type: end, kind: cap}
"""
N_ENTRIES = 4  # bend, tee, reducer, end


@pytest.fixture
def mission(tmp_path):
    path = tmp_path / "mission.yaml"
    path.write_text(MISSION)
    return path


def export(*args):
    return runner.invoke(app, ["export-map", *map(str, args)])


@pytest.mark.parametrize("fmt, suffix", [("c", ".h"), ("json", ".json"), ("bin", ".bin")])
def test_writes_each_format_and_confirms_on_stderr(mission, tmp_path, fmt, suffix):
    out = tmp_path / f"map{suffix}"
    res = export(mission, "--format", fmt, "--output", out)
    assert res.exit_code == 0, res.output
    assert res.stdout == ""
    data = out.read_bytes()
    bin_out = tmp_path / "ref.bin"
    assert export(mission, "--format", "bin", "-o", bin_out).exit_code == 0
    crc, map_id = struct.unpack_from("<IQ", bin_out.read_bytes(), 12)
    assert crc == zlib.crc32(bin_out.read_bytes()[32:])
    assert f"wrote {out}" in res.stderr
    assert f"{N_ENTRIES} entries" in res.stderr
    assert f"CRC-32 0x{crc:08x}" in res.stderr and f"map_id {map_id:016x}" in res.stderr
    if fmt == "bin":
        assert len(parse_bin(data)) == N_ENTRIES
    elif fmt == "json":
        assert parse_json(data).crc32 == crc
    else:
        text = data.decode("ascii")
        assert f"#define PIPEBOT_MAP_CRC32 UINT32_C(0x{crc:08x})" in text
        assert f"#define PIPEBOT_MAP_ID UINT64_C(0x{map_id:016x})" in text


def test_format_from_suffix(mission, tmp_path):
    out = tmp_path / "map.bin"
    res = export(mission, "-o", out)
    assert res.exit_code == 0, res.output
    assert parse_bin(out.read_bytes())


def test_json_summary_is_the_only_stdout(mission, tmp_path):
    out = tmp_path / "map.json"
    res = export(mission, "--format", "json", "--output", out, "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    fmap = parse_json(out.read_text())
    assert summary["path"] == str(out) and summary["format"] == "json"
    assert summary["format_version"] == 1 and summary["mission"] == "cli-map"
    assert summary["entries"] == N_ENTRIES
    assert summary["size_bytes"] == out.stat().st_size
    assert summary["crc32"] == fmap.crc32 and summary["map_id"] == fmap.map_id_hex
    assert isinstance(summary["warnings"], list)
    assert "wrote" not in res.stderr


@pytest.mark.parametrize("fmt", ["c", "json", "bin"])
def test_refuses_to_overwrite_and_leaves_the_file_alone(mission, tmp_path, fmt):
    out = tmp_path / "existing.out"
    out.write_bytes(b"keep me\n")
    res = export(mission, "--format", fmt, "--output", out)
    assert res.exit_code == 2
    assert f"{out} exists; pass --force to overwrite it" in res.stderr
    assert "Traceback" not in res.output
    assert out.read_bytes() == b"keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["existing.out", "mission.yaml"]


def test_force_overwrites(mission, tmp_path):
    out = tmp_path / "map.bin"
    out.write_bytes(b"old map")
    res = export(mission, "--format", "bin", "--output", out, "--force")
    assert res.exit_code == 0, res.output
    assert len(parse_bin(out.read_bytes())) == N_ENTRIES
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.bin", "mission.yaml"]  # no temp left


def test_unknown_format_is_exit_2(mission, tmp_path):
    out = tmp_path / "map.xml"
    res = export(mission, "--format", "xml", "--output", out)
    assert res.exit_code == 2
    assert "unknown format 'xml': choose one of c, json, bin" in res.stderr
    assert "Traceback" not in res.output
    assert not out.exists()


def test_no_format_and_unknown_suffix_is_exit_2(mission, tmp_path):
    res = export(mission, "--output", tmp_path / "map.txt")
    assert res.exit_code == 2
    assert "cannot tell the format" in res.stderr and "--format c|json|bin" in res.stderr


def test_missing_output_option_is_exit_2(mission):
    res = export(mission, "--format", "c")
    assert res.exit_code == 2


def test_bad_mission_is_exit_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(MISSION.replace("angle_deg: 90", "angle_deg: 200"))
    out = tmp_path / "map.h"
    res = export(bad, "--format", "c", "--output", out)
    assert res.exit_code == 2
    assert f"{bad}:5:" in res.stderr and "angle_deg" in res.stderr
    assert "Traceback" not in res.output
    assert not out.exists()
    res = export(tmp_path / "nope.yaml", "--format", "c", "--output", out)
    assert res.exit_code == 2 and "no such file" in res.stderr
    assert not out.exists()


def test_output_directory_missing_is_exit_2(mission, tmp_path):
    res = export(mission, "--format", "bin", "--output", tmp_path / "no" / "map.bin")
    assert res.exit_code == 2
    assert "does not exist" in res.stderr


def test_command_imports_no_heavy_modules(mission, tmp_path):
    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "import pipebot.cli.export\n"
        "from pipebot.cli.app import app\n"
        f"r = CliRunner().invoke(app, ['export-map', {str(mission)!r}, '-o', "
        f"{str(tmp_path / 'm.h')!r}])\n"
        "assert r.exit_code == 0, r.output\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'control', 'rerun'}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

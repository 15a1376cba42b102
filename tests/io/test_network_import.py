"""EPANET network import: routing, snapped bends, fittings, flow, errors (pipebot.io.network_import).

Fast tests use networks built in code (no wntr) and the hand-written tests/data/*.inp (wntr, skipped
without it); tests on the networks wntr ships are marked ``networks``.
"""

from __future__ import annotations

import importlib.util
import math
import re
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest

from pipebot.errors import MissionError, PipebotError, PlanningError
from pipebot.io.mission_file import load_mission, plan_loaded
from pipebot.io.network_import import (
    BEND_ANGLES_DEG,
    BEND_RADIUS_D,
    INSTALL_HINT,
    NetLink,
    NetNode,
    NetworkData,
    import_route,
    network_scale,
    snap_bend_deg,
)
from pipebot.mission.robot import Robot
from pipebot.units import M_PER_FT

DATA = Path(__file__).resolve().parents[1] / "data"
SMALL = DATA / "small-network.inp"
SCHEMATIC = DATA / "schematic-network.inp"
HAVE_WNTR = importlib.util.find_spec("wntr") is not None and importlib.util.find_spec("six") is not None
needs_wntr = pytest.mark.skipif(not HAVE_WNTR, reason=f"needs the wntr extra ({INSTALL_HINT})")
NOW = datetime(2025, 1, 2, 3, 4, 5, tzinfo=timezone.utc)


def make_net(nodes: dict, pipes: dict, *, unit_m: float = 1.0, flows=None) -> NetworkData:
    """A network from {node: ((x, y) [m], z)} and {pipe: (start, end, D [m], vertices [m], length)}."""
    nn = {n: NetNode(n, "junction", (xy[0] / unit_m, xy[1] / unit_m), z) for n, (xy, z) in nodes.items()}
    links = {}
    for name, (a, b, d, verts, length) in pipes.items():
        pts = np.array([nodes[a][0], *verts, nodes[b][0]], dtype=float)
        if length is None:
            length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        links[name] = NetLink(name, "pipe", a, b, length, d, tuple((x / unit_m, y / unit_m) for x, y in verts))
    return NetworkData("hand", "hand.inp", nn, links, "test", flows)


def bend_angles(plan) -> list[float]:
    return [e.angle_deg for e in plan.route.ct if e.type.value == "bend"]


def arc_saving_m(angle_deg: float, diameter_m: float) -> float:
    """Pipe length an elbow of radius 1.5 D saves against its two tangents: 2 R tan(a/2) - R a."""
    r = BEND_RADIUS_D * diameter_m
    a = math.radians(angle_deg)
    return 2 * r * math.tan(a / 2) - r * a


# --------------------------------------------------------------------------------------------
# Pure parts (no wntr)


@pytest.mark.parametrize(
    ("angle", "snapped"),
    [(0.0, 0.0), (3.0, 0.0), (6.99, 0.0), (7.0, 11.25), (16.0, 11.25), (17.0, 22.5), (33.0, 22.5),
     (34.0, 45.0), (67.0, 45.0), (68.0, 90.0), (95.0, 90.0), (104.0, 112.5), (130.0, 135.0),
     (180.0, 135.0)],
)
def test_snap_bend_to_standard_elbows(angle, snapped):
    assert snap_bend_deg(angle) == snapped


@pytest.mark.parametrize("bad", [-1.0, 181.0, math.nan])
def test_snap_bend_rejects_angles_outside_0_180(bad):
    with pytest.raises(ValueError, match="angle_deg"):
        snap_bend_deg(bad)


def _grid(unit_m=1.0, lengths=None):
    nodes = {f"N{i}": ((100.0 * i, 30.0 * (i % 2)), 0.0) for i in range(6)}
    pipes = {f"P{i}": (f"N{i}", f"N{i + 1}", 0.3, [], None if lengths is None else lengths[i]) for i in range(5)}
    return make_net(nodes, pipes, unit_m=unit_m)


def test_scale_detects_feet_and_metres_and_schematic():
    feet = network_scale(_grid(unit_m=M_PER_FT))
    assert feet.to_scale and feet.unit == "US feet" and feet.m_per_unit == M_PER_FT
    metres = network_scale(_grid())
    assert metres.to_scale and metres.unit == "metres" and metres.m_per_unit == 1.0
    schematic = network_scale(_grid(lengths=[50.0, 900.0, 104.4, 2000.0, 10.0]))
    assert not schematic.to_scale and schematic.agreement < 0.9


def test_schematic_network_refused_for_bends_and_imported_without():
    net = _grid(lengths=[50.0, 900.0, 104.4, 2000.0, 10.0])
    with pytest.raises(PipebotError, match="not to scale.*--no-bends"):
        import_route(net, "N0", "N5")
    res = import_route(net, "N0", "N5", bends=False)
    assert bend_angles(res.plan) == []
    assert res.plan.route.length_m == pytest.approx(50 + 900 + 104.4 + 2000 + 10, abs=1e-6)


def test_feet_coordinates_are_converted():
    """A pipe 1000 ft long on the map, 304.8 m in the file: the route is 304.8 m."""
    nodes = {"A": ((0.0, 0.0), 0.0), "B": ((304.8, 0.0), 0.0), "C": ((304.8, 304.8), 0.0),
             "D": ((609.6, 304.8), 0.0)}
    pipes = {"P1": ("A", "B", 0.3, [], None), "P2": ("B", "C", 0.3, [], None), "P3": ("C", "D", 0.3, [], None)}
    res = import_route(make_net(nodes, pipes, unit_m=M_PER_FT), "A", "D")
    assert bend_angles(res.plan) == [pytest.approx(90.0), pytest.approx(90.0)]
    assert res.plan.route.length_m == pytest.approx(3 * 304.8 - 2 * arc_saving_m(90, 0.3), abs=1e-6)
    end = res.plan.route.position(res.plan.route.length_m)
    assert end[:2] == pytest.approx([609.6, 304.8], abs=1e-3)  # positions in metres from the start


def test_random_polylines_give_only_standard_bends_and_plan():
    """Invariant: whatever the map's turning angles, the CT lists only standard elbows, the mission
    plans along the route's pipes, and its length is the pipes' length less the elbows' savings."""
    rng = np.random.default_rng(20250102)
    for _ in range(15):
        heading, p = 0.0, np.zeros(2)
        pts = [p]
        for _ in range(9):
            heading += math.radians(rng.uniform(-100, 100))
            p = p + rng.uniform(15, 120) * np.array([math.cos(heading), math.sin(heading)])
            pts.append(p)
        names = ["A", "N3", "N6", "B"]
        nodes = {n: (tuple(pts[3 * i]), 10.0 + rng.uniform(-3, 3)) for i, n in enumerate(names)}
        pipes = {f"P{i + 1}": (names[i], names[i + 1], 0.3, pts[3 * i + 1:3 * i + 3], None) for i in range(3)}
        res = import_route(make_net(nodes, pipes), "A", "B")
        for a in bend_angles(res.plan):
            assert min(abs(a - s) for s in BEND_ANGLES_DEG) < 1e-4, a  # positions written to 1 um
        assert {pid.split(".")[0] for pid in res.plan.path_pipes} == {"P1", "P2", "P3"}
        saving = sum(arc_saving_m(a, 0.3) for a in bend_angles(res.plan))
        assert res.plan.route.length_m == pytest.approx(res.stats["pipe_length_m"] - saving, abs=1e-3)
        assert res.stats["max_shift_xy_m"] < 40.0


def test_short_pipes_between_corners_get_smaller_bends():
    """A 0.6 m jog between two 90 deg corners cannot hold two 1.5 D elbows (0.45 m tangents each)."""
    nodes = {"A": ((0.0, 0.0), 0.0), "B": ((100.0, 0.0), 0.0), "C": ((100.0, 0.6), 0.0),
             "D": ((200.0, 0.6), 0.0)}
    pipes = {"P1": ("A", "B", 0.3, [], None), "P2": ("B", "C", 0.3, [], None), "P3": ("C", "D", 0.3, [], None)}
    res = import_route(make_net(nodes, pipes), "A", "D")
    angles = bend_angles(res.plan)
    assert angles and all(a < 90.0 for a in angles)
    assert res.plan.path_pipes == ("P1", "P2", "P3")


def test_no_doubling_back_through_a_junction():
    """Reaching B needs a 174 deg turn at the tee J: refused with bends, allowed schematically."""
    nodes = {"A": ((0.0, 0.0), 0.0), "J": ((100.0, 0.0), 0.0), "B": ((0.0, 10.0), 0.0),
             "C": ((200.0, 0.0), 0.0)}
    pipes = {"P1": ("A", "J", 0.3, [], None), "P2": ("J", "B", 0.3, [], None), "P3": ("J", "C", 0.3, [], None)}
    net = make_net(nodes, pipes)
    with pytest.raises(PlanningError, match="turns sharper than 135 deg"):
        import_route(net, "A", "B")
    assert import_route(net, "A", "B", bends=False).plan.path_pipes == ("P1", "P2")


def test_climb_too_steep_against_the_flow_is_avoided():
    """The short way climbs 30 deg against 1.5 m/s (the default robot holds ~26 deg): go around."""
    h = 100.0 * math.sin(math.radians(30))
    nodes = {"A": ((0.0, 0.0), 0.0), "B": ((100.0, 0.0), h), "M": ((50.0, 300.0), h / 2)}
    pipes = {"STEEP": ("A", "B", 0.3, [], 100.0), "L1": ("A", "M", 0.3, [], None), "L2": ("M", "B", 0.3, [], None)}
    calm = make_net(nodes, pipes)
    assert import_route(calm, "A", "B").plan.path_pipes == ("STEEP",)
    against = make_net(nodes, pipes, flows={"STEEP": -1.5, "L1": 0.0, "L2": 0.0})
    assert import_route(against, "A", "B").plan.path_pipes[-1] == "L2"


def test_impossible_elevations_are_clamped_and_warned():
    nodes = {"A": ((0.0, 0.0), 0.0), "B": ((50.0, 0.0), 0.0), "C": ((60.0, 0.0), 12.0), "D": ((160.0, 0.0), 12.0)}
    pipes = {"P1": ("A", "B", 0.3, [], None), "UP": ("B", "C", 0.3, [], None), "P3": ("C", "D", 0.3, [], None)}
    res = import_route(make_net(nodes, pipes), "A", "D")
    assert any("pipe UP" in w.path and "clamped to +90 deg" in w.message for w in res.warnings)
    assert "Warning: pipe UP" in res.text
    assert max(res.plan.route.slope_rad(np.linspace(0, res.plan.route.length_m, 2000))) == pytest.approx(
        math.pi / 2, abs=1e-6)


def test_unknown_node_gets_a_suggestion():
    with pytest.raises(MissionError) as info:
        import_route(_grid(), "N0", "N55")
    text = str(info.value)
    assert "hand.inp: error: --to: no node 'N55' in hand (did you mean 'N5'?)" in text


def test_robot_limits_choose_the_pipes():
    """A robot that fits 150 mm takes the small shortcut, and the mission carries that robot."""
    nodes = {"A": ((0.0, 0.0), 0.0), "B": ((100.0, 0.0), 0.0), "C": ((100.0, 100.0), 0.0)}
    pipes = {"BIG1": ("A", "B", 0.3, [], None), "BIG2": ("B", "C", 0.3, [], None), "SMALL": ("A", "C", 0.15, [], None)}
    net = make_net(nodes, pipes)
    assert import_route(net, "A", "C").plan.path_pipes == ("BIG1", "BIG2")
    small = Robot(min_pipe_diameter_m=0.145, max_pipe_diameter_m=0.2)
    res = import_route(net, "A", "C", robot=small)
    assert res.plan.path_pipes == ("SMALL",)
    assert res.mission.robot.min_pipe_diameter_m == 0.145


# --------------------------------------------------------------------------------------------
# The hand-written .inp files (wntr)


@pytest.fixture(scope="module")
def small_net():
    if not HAVE_WNTR:
        pytest.skip(f"needs the wntr extra ({INSTALL_HINT})")
    from pipebot.io.network_import import load_network

    return load_network(SMALL)


@pytest.fixture(scope="module")
def small_route(small_net):
    return import_route(small_net, "J1", "J6", now=NOW)


def test_small_network_route_skips_the_small_shortcut(small_route):
    assert small_route.stats["route_pipes"] == ["P1", "P2", "P3", "P4", "P5"]  # not the 150 mm P20
    assert small_route.stats["pipe_length_m"] == pytest.approx(850.039996, abs=1e-3)


def test_small_network_ct_lists_its_fittings(small_route):
    """The file's geometry: a wiggle (2.3 deg, a joint), a tee with its branch to the right, a 90 deg
    corner, a cross, 45 deg right at a vertex and at J4 with 300 -> 250 mm, a tee, 20 deg (-> 22.5)."""
    got = [(e.type.value, e.action.value, round(e.angle_deg, 6), e.branch_side) for e in small_route.plan.route.ct]
    assert got == [
        ("tee", "straight", 0.0, "right"),
        ("bend", "turn_left", 90.0, None),
        ("cross", "straight", 0.0, "left+right"),
        ("bend", "turn_right", 45.0, None),
        ("bend", "turn_right", 45.0, None),
        ("reducer", "straight", 0.0, None),
        ("tee", "straight", 0.0, "right"),
        ("bend", "turn_right", 22.5, None),
        ("end", "stop", 0.0, None),
    ]
    assert small_route.plan.route.ct[-1].end_kind == "cap"
    assert small_route.plan.route.ct[5].diameter_after_m == pytest.approx(0.25)


def test_small_network_route_length_is_pipe_length_less_elbow_savings(small_route):
    saving = (arc_saving_m(90, 0.3) + 2 * arc_saving_m(45, 0.3) + arc_saving_m(22.5, 0.25))
    assert small_route.plan.route.length_m == pytest.approx(850.039996 - saving, abs=1e-5)


def test_written_file_plans_unchanged(small_route, tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(small_route.text)
    plan = plan_loaded(load_mission(path))
    assert plan.path_pipes == small_route.plan.path_pipes
    assert [e.as_dict() for e in plan.route.ct] == [e.as_dict() for e in small_route.plan.route.ct]
    stubs = {p.id for p in plan.mission.network.pipes if "@" in p.id}
    assert stubs == {"P10@J2", "P11@J3", "P12@J3", "P20@J5"}


def test_header_says_where_the_mission_came_from(small_route):
    head = [line for line in small_route.text.splitlines() if line.startswith("#")]
    text = "\n".join(head)
    assert "2025-01-02T03:04:05Z" in text and "wntr 1.5" in text
    assert "small-network" in text and "J1 -> J6" in text and "to scale, metres" in text
    assert small_route.text.splitlines()[len(head)] == "schema_version: 1"


def test_flow_from_the_hydraulic_run(small_net):
    """Demand 5 L/s at the dead end J6: P5 (250 mm) carries exactly that; 2 L/s leave at the tee J2."""
    from pipebot.io.network_import import load_network

    net = load_network(SMALL, flow_at_h=0)
    res = import_route(net, "J1", "J6")
    flow = {p.id: p.flow_m_per_s for p in res.mission.network.pipes}
    area = {0.3: math.pi * 0.3**2 / 4, 0.25: math.pi * 0.25**2 / 4}
    assert flow["P5.s1"] == pytest.approx(0.005 / area[0.25], abs=2e-4)
    assert (flow["P1.s1"] - flow["P2.s1"]) * area[0.3] == pytest.approx(0.002, abs=2e-5)
    assert all(v > 0 for k, v in flow.items() if "@" not in k)
    back = import_route(net, "J6", "J1")
    assert {p.id: p.flow_m_per_s for p in back.mission.network.pipes}["P5.s1"] == pytest.approx(-flow["P5.s1"])
    assert "hydraulic run at t = 0 h" in res.text


def test_pipe_the_robot_cannot_fit_is_named(small_net):
    with pytest.raises(PlanningError, match=r"needs pipe 'P10' \(diameter 150 mm; the robot fits 229-559 mm\)"):
        import_route(small_net, "J1", "J10")


@pytest.mark.parametrize(("start", "goal", "what"), [("R1", "J1", "pump 'PU1' (a pump)"),
                                                     ("J12", "J13", "valve 'V1' (a valve)")])
def test_pumps_and_valves_are_not_travelled(small_net, start, goal, what):
    with pytest.raises(PlanningError, match=re.escape(what)):
        import_route(small_net, start, goal)


def test_entering_at_a_tee_with_the_shortcut_as_a_stub(small_net):
    res = import_route(small_net, "J0", "J6")
    first = res.plan.route.ct[0]
    assert (first.type.value, first.action.value, first.branch_side) == ("tee", "straight", "left")


def test_no_bends_on_a_to_scale_network(small_net):
    res = import_route(small_net, "J1", "J6", bends=False)
    assert {e.type.value for e in res.plan.route.ct} == {"tee", "cross", "reducer", "end"}
    assert res.plan.path_pipes == ("P1", "P2", "P3", "P4", "P5")


@needs_wntr
def test_schematic_inp_refused_then_imported_with_no_bends():
    from pipebot.io.network_import import import_network

    with pytest.raises(PipebotError, match="not to scale") as info:
        import_network(SCHEMATIC, "J1", "J3")
    assert "--no-bends" in str(info.value)
    res = import_network(SCHEMATIC, "J1", "J3", bends=False)
    ct = [(e.type.value, e.action.value, e.direction) for e in res.plan.route.ct]
    assert ct == [("cross", "turn_left", "left"), ("end", "stop", None)]
    # 350 + 90 m of pipe; the cross takes D/2 from each and turns on an arc of radius D/2
    assert res.plan.route.length_m == pytest.approx(440.0 - 0.3 + math.pi / 2 * 0.15, abs=1e-6)


@needs_wntr
def test_unreachable_goal(tmp_path):
    from pipebot.io.network_import import import_network

    text = SMALL.read_text().replace("[RESERVOIRS]", " J90 5 0\n J91 5 0\n\n[RESERVOIRS]").replace(
        "[PUMPS]", " P90 J90 J91 50 300 130 0 Open\n\n[PUMPS]").replace(
        "[VERTICES]", " J90 1000 1000\n J91 1050 1000\n\n[VERTICES]")
    inp = tmp_path / "island.inp"
    inp.write_text(text)
    with pytest.raises(PlanningError, match="'J90' cannot be reached from 'J1' in island: they are not connected"):
        import_network(inp, "J1", "J90")


@needs_wntr
@pytest.mark.parametrize(
    ("text", "located"),
    [
        ("[JUNCTIONS]\n J1 10 0\n J2 abc 0\n[OPTIONS]\n Units LPS\n", ":3:5: error: [JUNCTIONS] J2: field 2 must be a number (got 'abc')"),
        ("[JUNCTIONS]\n J1 10 0\n[PIPES]\n P1 J1 J1x 100 300 130 0 Open\n[OPTIONS]\n Units LPS\n",
         ":4:8: error: [PIPES] P1: unknown node 'J1x' (did you mean 'J1'?)"),
        ("hello world\n", ":1:1: error: text before the first [SECTION] header"),
        ("[JUNCTIONS]\n J1 10 0\n[RESERVOIRS]\n R1 100\n[PIPES]\n P1 J1 R1 100 300 100 0 Open\n",
         ":1:1: error: [OPTIONS]: no flow units given"),
    ],
)
def test_unreadable_files_are_located(tmp_path, text, located):
    from pipebot.io.network_import import load_network

    inp = tmp_path / "bad.inp"
    inp.write_text(text)
    with pytest.raises(MissionError) as info:
        load_network(inp)
    assert f"{inp}{located}" in str(info.value)


def test_missing_file_and_directory(tmp_path):
    from pipebot.io.network_import import resolve_source

    with pytest.raises(MissionError, match="is a directory"):
        resolve_source(tmp_path)
    if HAVE_WNTR:
        with pytest.raises(MissionError, match=r"no such file, and not a network wntr ships \(did you mean 'ky4'\?\)"):
            resolve_source("ky5")


def test_missing_wntr_says_how_to_install(monkeypatch):
    import sys

    from pipebot.io.network_import import load_network

    monkeypatch.setitem(sys.modules, "wntr", None)
    with pytest.raises(PipebotError, match=re.escape("pip install 'pipebot[networks]'")):
        load_network(SMALL)


# --------------------------------------------------------------------------------------------
# The networks wntr ships


@pytest.fixture(scope="module")
def ky4():
    if not HAVE_WNTR:
        pytest.skip(f"needs the wntr extra ({INSTALL_HINT})")
    from pipebot.io.network_import import load_network

    return load_network("ky4", flow_at_h=12)


KY4_FROM, KY4_TO = "J-246", "J-5"


@pytest.mark.networks
def test_ky4_route_over_2_km_imports_and_plans(ky4, tmp_path):
    res = import_route(ky4, KY4_FROM, KY4_TO, now=NOW)
    path = tmp_path / "ky4.yaml"
    path.write_text(res.text)
    plan = plan_loaded(load_mission(path))
    assert plan.route.length_m > 2000.0
    assert plan.route.length_m == pytest.approx(res.stats["pipe_length_m"], rel=1e-3)
    kinds = [e.type.value for e in plan.route.ct]
    assert kinds.count("bend") >= 5 and kinds.count("tee") >= 2 and kinds.count("cross") >= 2
    for a in bend_angles(plan):
        assert min(abs(a - s) for s in BEND_ANGLES_DEG) < 1e-4
    assert any(e.action.value.startswith("turn") for e in plan.route.ct if e.type.value in ("tee", "cross"))
    # every route pipe of the file appears, in order, in the planned path
    real = [pid.split(".")[0] for pid in plan.path_pipes]
    assert list(dict.fromkeys(real)) == res.stats["route_pipes"]
    assert res.stats["coordinates"]["unit"] == "US feet"
    assert any(p.flow_m_per_s != 0 for p in plan.mission.network.pipes)
    assert res.stats["max_shift_xy_m"] < 50.0


@pytest.mark.networks
@needs_wntr
def test_ky4_by_name_in_any_case():
    from pipebot.io.network_import import resolve_source

    assert resolve_source("KY4")[0] == "ky4" and resolve_source("ky4.inp")[2] is True


@pytest.mark.networks
def test_ky4_small_pipes_refused_with_names(ky4):
    with pytest.raises(PlanningError, match=r"pipe 'P-\d+' \(diameter 152 mm"):
        import_route(ky4, "J-246", "J-1")


@pytest.mark.networks
@needs_wntr
def test_net3_is_schematic():
    from pipebot.io.network_import import import_network

    with pytest.raises(PipebotError, match="Net3 are not to scale"):
        import_network("Net3", "151", "177")
    res = import_network("Net3", "151", "177", bends=False, flow_at_h=6)
    kinds = {e.type.value for e in res.plan.route.ct}
    assert "bend" not in kinds and {"tee", "cross"} <= kinds


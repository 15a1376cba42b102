"""Every shipped mission plans, and its CT array is what its header says."""

from __future__ import annotations

import pytest

from pipebot.io.mission_file import load_mission, plan_loaded

from .conftest import MISSIONS

EXPECTED_CT = {
    "lab-14in-pipe.yaml": [("end", "stop")],
    "bend-90.yaml": [("bend", "turn_left"), ("end", "stop")],
    "tee-branch.yaml": [("tee", "turn_right"), ("end", "stop")],
    "tee-straight.yaml": [("tee", "straight"), ("end", "stop")],
}

NETWORK_CT = (
    ["tee:straight", "bend:turn_left", "bend:turn_right", "tee:turn_left", "bend:turn_right",
     "cross:straight", "reducer:straight", "bend:turn_left", "bend:turn_right", "tee:turn_right",
     "bend:turn_left", "tee:straight", "bend:turn_right", "bend:turn_left", "cross:turn_left",
     "bend:turn_right", "reducer:straight", "tee:straight", "bend:turn_left", "bend:turn_right",
     "bend:turn_down", "bend:turn_up", "bend:turn_up", "bend:turn_down", "end:stop"]
)


def all_missions():
    return sorted(p.name for p in MISSIONS.glob("*.yaml"))


@pytest.mark.parametrize("name", all_missions())
def test_shipped_mission_plans_with_a_header(name):
    path = MISSIONS / name
    assert path.read_text().startswith("#"), "every shipped mission starts with a comment header"
    plan = plan_loaded(load_mission(path))
    assert plan.route.ct[-1].type.value == "end"
    if name in EXPECTED_CT:
        assert [(e.type.value, e.action.value) for e in plan.route.ct] == EXPECTED_CT[name]


@pytest.mark.parametrize("name, min_length", [("network-district.yaml", 200.0),
                                              ("network-reference-1km.yaml", 1000.0)])
def test_network_missions(name, min_length):
    plan = plan_loaded(load_mission(MISSIONS / name))
    assert plan.route.length_m >= min_length
    assert [f"{e.type.value}:{e.action.value}" for e in plan.route.ct] == NETWORK_CT
    # elbow angles come from the node geometry (elevation changes add a little)
    for e in plan.route.ct:
        if e.type.value == "bend":
            assert min(abs(e.angle_deg - a) for a in (22.5, 45.0, 90.0)) < 0.5


def test_lab_mission_matches_the_paper():
    plan = plan_loaded(load_mission(MISSIONS / "lab-14in-pipe.yaml"))
    m = plan.mission
    assert plan.route.segments[0].diameter_start_m == pytest.approx(13.124 * 0.0254)
    assert m.controller.speed_m_per_s == pytest.approx(0.10)
    assert m.controller.standoff_m == pytest.approx(14 * 0.0254)
    assert (m.scenario.initial_phi_deg, m.scenario.initial_psi_deg) == (10, 10)
    assert plan.route.ct[0].end_kind == "cap"

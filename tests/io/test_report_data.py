"""`pipebot report`'s data (pipebot.io.report_data): what the figures plot equals the run's columns and
what the tables say equals what the per-run summaries give; bad folders are clear errors."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from pipebot.cli import app
from pipebot.errors import PipebotError
from pipebot.io import report_data as rd
from pipebot.io.campaign import percentile_summary, wilson_interval
from pipebot.io.results import read_timeseries

from ..conftest import MISSIONS

runner = CliRunner()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PIPEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def _simulate(out, mission, *extra):
    res = runner.invoke(app, ["simulate", str(mission), "--out", str(out), "--force", *extra])
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A tee taken into its branch (a turn, VVA) and the lab pipe (initial deviations, the stop)."""
    base = tmp_path_factory.mktemp("report-runs")
    mp = pytest.MonkeyPatch()
    mp.setenv("PIPEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))
    try:
        tee = _simulate(base / "tee", MISSIONS / "tee-branch.yaml", "--seed", "1")
        lab = _simulate(base / "lab", MISSIONS / "lab-14in-pipe.yaml", "--seed", "2")
        camp = _simulate(base / "camp", MISSIONS / "tee-branch.yaml", "--runs", "3", "--particles", "300")
    finally:
        mp.undo()
    return {"tee": tee, "lab": lab, "camp": camp}


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


# ------------------------------------------------------------------------------- run figures


def test_plotted_series_are_the_run_columns(runs):
    d = rd.load_report_data(runs["tee"])
    assert isinstance(d, rd.RunData)
    cols = read_timeseries(runs["tee"] / "timeseries.parquet")
    np.testing.assert_array_equal(d.motion.t_s, cols["t_s"])
    np.testing.assert_array_equal(d.motion.v_m_per_s, cols["v_m_per_s"])
    np.testing.assert_array_equal(d.motion.v_target_m_per_s, cols["v_target_m_per_s"])
    np.testing.assert_array_equal(d.motion.phi_deg, np.degrees(cols["phi_rad"]))
    np.testing.assert_array_equal(d.localization.s_m, cols["s_true_map_m"])
    np.testing.assert_array_equal(d.localization.error_m, cols["s_est_m"] - cols["s_true_map_m"])
    np.testing.assert_array_equal(d.localization.two_sigma_m, 2.0 * cols["s_std_m"])
    np.testing.assert_array_equal(d.localization.phase, cols["phase"])
    k = int(np.argmax(np.abs(cols["s_est_m"] - cols["s_true_map_m"])))
    assert d.localization.worst_s_m == cols["s_true_map_m"][k]
    assert abs(d.localization.worst_error_m) == pytest.approx(d.summary["localization_max_error_m"], abs=1e-6)
    np.testing.assert_array_equal(d.ranging.range_m, cols["range_m"])
    np.testing.assert_array_equal(d.ranging.expected_m, cols["range_expected_m"])
    np.testing.assert_array_equal(d.energy.s_m, cols["s_true_m"])
    np.testing.assert_array_equal(d.energy.energy_wh, cols["energy_wh"])
    np.testing.assert_array_equal(d.plan.track_xyz_m, np.stack([cols["x_m"], cols["y_m"], cols["z_m"]], axis=1))
    # phase-2 intervals are where the phase column is 2, labelled with its CT index
    assert [iv[2] for iv in d.motion.config_intervals_s] == [0]
    rows = np.flatnonzero(cols["phase"] == 2)
    assert d.motion.config_intervals_s[0][0] == cols["t_s"][rows[0]]


def test_stabilization_and_stop_are_the_papers_figs_3_and_9(runs):
    d = rd.load_report_data(runs["lab"])
    cols = read_timeseries(runs["lab"] / "timeseries.parquet")
    st = d.stabilization
    n = st.t_s.size
    assert n > 5 and st.t_s[-1] <= st.window_s
    np.testing.assert_array_equal(st.t_s, cols["t_s"][:n])
    np.testing.assert_array_equal(st.phi_deg, np.degrees(cols["phi_rad"][:n]))
    np.testing.assert_array_equal(st.psi_deg, np.degrees(cols["psi_rad"][:n]))
    assert st.phi_deg[0] == pytest.approx(10.0) and st.band_deg == 2.0
    assert st.settling_time_s == d.summary["stabilization_settling_time_s"]
    # the stop: front-to-end distance, the 14-in stand-off, the final gap of the summary
    sp = d.stop
    front = d.route.front_offset_m
    expected = d.summary["truth_route_length_m"] - (cols["s_true_m"] + front)
    np.testing.assert_allclose(sp.distance_m, expected[-sp.distance_m.size:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sp.t_s, cols["t_s"][-sp.t_s.size:])
    assert sp.standoff_m == pytest.approx(14 * 0.0254)
    assert sp.distance_m[-1] == pytest.approx(d.summary["final_distance_to_end_m"], abs=1e-5)
    assert d.fitting_panels == () and d.fittings_reached == 0  # a straight pipe


def test_fitting_panel_is_wheel_speeds_against_the_vva_ratios(runs):
    from pipebot.core.robot.commands import vva_speed_ratios

    d = rd.load_report_data(runs["tee"])
    cols = read_timeseries(runs["tee"] / "timeseries.parquet")
    (panel,) = d.fitting_panels
    f = panel.fitting
    assert (f.index, f.type, f.action) == (0, "tee", "turn_right")
    np.testing.assert_array_equal(panel.vva, vva_speed_ratios(f.radius_m, f.diameter_m, f.direction))
    np.testing.assert_allclose(panel.vva, [1.0, 1.0 + math.sqrt(3) / 2, 1.0 - math.sqrt(3) / 2])
    w = np.stack([cols[f"wheel_speed_{i}_rad_per_s"] for i in (1, 2, 3)], axis=1)
    t_in = cols["t_s"][np.searchsorted(np.maximum.accumulate(cols["s_true_map_m"]), f.s_m)]
    rows = np.flatnonzero(np.isin(cols["t_s"], panel.t_s + t_in))
    assert rows.size == panel.t_s.size
    expected = w[rows] / w[rows].mean(axis=1, keepdims=True)
    ok = np.isfinite(panel.ratio)
    np.testing.assert_allclose(panel.ratio[ok], expected[ok], rtol=1e-12)
    # during phase 2 the wheels follow the allocation
    p2 = (panel.t_s >= panel.phase2_s[0]) & (panel.t_s < panel.phase2_s[1])
    assert p2.any()
    np.testing.assert_allclose(np.nanmedian(panel.ratio[p2], axis=0), panel.vva, atol=0.05)


def test_fitting_panels_are_capped(runs, tmp_path, monkeypatch):
    monkeypatch.setattr(rd, "MAX_FITTING_PANELS", 0)
    d = rd.load_report_data(runs["tee"])
    assert d.fitting_panels == () and d.fittings_reached == 1
    assert any("first 0 of the 1 fittings" in n for n in d.notes)


def test_header_answers_did_it_work_and_where(runs):
    d = rd.load_report_data(runs["tee"])
    h = d.header
    assert h.outcome == "SUCCESS" and "reached the goal" in h.outcome_detail
    facts = dict(h.facts)
    assert facts["mission"] == "tee-branch" and facts["seed"] == "1" and facts["pipebot"] == rd.current_version()
    table = dict(h.table)
    assert table["seed"] == "1" and table["configurations passed"] == "1 / 1"
    assert any(s.startswith("largest localization error") for s in h.struggles)
    assert h.reproduce.startswith("pipebot simulate ") and "--seed 1" in h.reproduce


def test_unknown_summary_keys_are_shown_not_refused(runs, tmp_path):
    run = _copy(runs["tee"], tmp_path / "run")
    s = json.loads((run / "summary.json").read_text())
    s["configurations"] = [{"index": 0, "passed": True, "outcome": "passed"}]
    s["future_metric_m"] = 1.5
    (run / "summary.json").write_text(json.dumps(s))
    d = rd.load_report_data(run)
    assert dict(d.header.table)["future_metric_m"] == "1.5"


def test_failed_run_gets_its_report_with_the_failure_placed(runs, tmp_path):
    mission = tmp_path / "short.yaml"
    text = (MISSIONS / "tee-branch.yaml").read_text()
    mission.write_text(text.replace("sensors:", "scenario:\n  duration_limit_s: 8\nsensors:", 1))
    run = _simulate(tmp_path / "failed", mission, "--seed", "1")
    d = rd.load_report_data(run)
    assert d.header.outcome == "FAILED" and "time_limit" in d.header.outcome_detail
    cols = read_timeseries(run / "timeseries.parquet")
    assert d.plan.failure_label == "time_limit"
    assert d.plan.failure_xy_m == (cols["x_m"][-1], cols["y_m"][-1])
    assert d.motion.failure_t_s == pytest.approx(cols["t_s"][-1], abs=0.3)
    assert d.header.struggles[0].startswith("failed: time_limit")


def test_interrupted_run_without_time_series_or_mission(runs, tmp_path):
    run = _copy(runs["tee"], tmp_path / "run")
    s = json.loads((run / "summary.json").read_text())
    s.update(success=False, reached_goal=False, failure="interrupted")
    (run / "summary.json").write_text(json.dumps(s))
    (run / "timeseries.parquet").unlink()
    (run / "events.json").unlink()
    d = rd.load_report_data(run)
    assert d.header.outcome == "INTERRUPTED"
    assert d.columns is None and d.motion is None and d.localization is None and d.fitting_panels == ()
    assert d.plan is not None and d.plan.track_xyz_m is None  # the route from mission.yaml
    assert any("no timeseries.parquet" in n for n in d.notes) and any("no events.json" in n for n in d.notes)
    (run / "mission.yaml").unlink()
    d = rd.load_report_data(run)
    assert d.plan is None and d.route is None and any("no mission.yaml" in n for n in d.notes)


def test_run_without_mission_draws_the_recorded_track(runs, tmp_path):
    run = _copy(runs["tee"], tmp_path / "run")
    (run / "mission.yaml").unlink()
    d = rd.load_report_data(run)
    assert d.plan.route_xyz_m is None and d.plan.track_xyz_m is not None and d.fitting_panels == ()
    assert d.header.reproduce is None


# ----------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("make, message", [
    (lambda p: p, "neither a run folder"),
    (lambda p: (p / "timeseries.parquet").write_bytes(b"x") or p, "no summary.json"),
    (lambda p: (p / "summary.json").write_text('{"success": tr') or p, "not valid JSON"),
    (lambda p: (p / "summary.json").write_text("[1, 2]") or p, "not a run summary"),
    (lambda p: (p / "summary.json").write_text('{"success": true}') or p, "no pipebot_version"),
    (lambda p: (p / "summary.json").write_text('{"success": true, "pipebot_version": "0.0.3"}') or p,
     "incompatible version"),
    (lambda p: (p / "summary.json").write_text('{"success": true, "pipebot_version": "7.0.0"}') or p,
     "incompatible version"),
    (lambda p: (p / "summary.json").write_text('{"success": true, "pipebot_version": "0.1.0", '
                                               '"energy_wh": "lots"}') or p, "energy_wh must be a number"),
])
def test_bad_folders_are_clear_errors(tmp_path, make, message):
    folder = tmp_path / "f"
    folder.mkdir()
    make(folder)
    with pytest.raises(PipebotError, match=message):
        d = rd.load_report_data(folder)
        if isinstance(d, rd.RunData):  # a field is checked when it is used
            rd.run_table(d.summary, d.route)


def test_not_a_folder(tmp_path):
    with pytest.raises(PipebotError, match="does not exist"):
        rd.load_report_data(tmp_path / "nothing")
    (tmp_path / "file").write_text("x")
    with pytest.raises(PipebotError, match="is not a folder"):
        rd.load_report_data(tmp_path / "file")


@pytest.mark.parametrize("keep", [0, 100, 0.5])
def test_truncated_parquet_is_a_clear_error(runs, tmp_path, keep):
    run = _copy(runs["tee"], tmp_path / "run")
    data = (run / "timeseries.parquet").read_bytes()
    n = int(len(data) * keep) if isinstance(keep, float) else keep
    (run / "timeseries.parquet").write_bytes(data[:n])
    with pytest.raises(PipebotError, match="not a readable Parquet file"):
        rd.load_report_data(run)


def test_truncated_events_are_a_clear_error(runs, tmp_path):
    run = _copy(runs["tee"], tmp_path / "run")
    text = (run / "events.json").read_text()
    (run / "events.json").write_text(text[: len(text) // 2])
    with pytest.raises(PipebotError, match="events.json is not valid JSON"):
        rd.load_report_data(run)


def test_versions_compatible():
    assert rd.versions_compatible("0.1.0", "0.1.7")
    assert not rd.versions_compatible("0.1.0", "0.2.0")
    assert rd.versions_compatible("1.2.0", "1.9.1")
    assert not rd.versions_compatible("1.2.0", "2.0.0")
    assert not rd.versions_compatible("dev", "0.1.0")


# ------------------------------------------------------------------------------------ campaign


def _summary(seed, passed, errors, *, total=3, failure=None, success=None, wrong=0, loc=0.01):
    success = (failure is None and passed == total) if success is None else success
    return {"seed": seed, "success": success, "reached_goal": success, "failure": failure,
            "configurations_total": total, "configurations_passed": passed, "switch_errors_m": errors,
            "wrong_turns": wrong, "localization_rmse_m": loc / 2, "localization_max_error_m": loc,
            "sim_time_s": 100.0 + seed, "energy_wh": 1.0 + seed / 10, "route_length_m": 500.0,
            "final_distance_to_end_m": 0.36 if success else None, "mission": "m", "pipebot_version": "0.1.0",
            "n_particles": 1000}


SUMMARIES = [
    _summary(0, 3, [0.001, -0.002, 0.003]),
    _summary(1, 3, [0.004, 0.0, -0.001]),
    _summary(2, 1, [0.002, 0.5, None], failure="wrong_turn", wrong=1, loc=0.6),
    _summary(3, 0, [-0.007, None, None], failure="jam"),
    _summary(4, 3, [0.0005, 0.001, 0.002], failure="hit_end", success=False),
]


def test_per_configuration_table_is_computed_from_the_run_summaries():
    rows = rd.per_configuration(SUMMARIES, None)
    assert [r.index for r in rows] == [0, 1, 2, 3]
    # CT i reached when configurations_passed >= i, passed when > i; the end: success among those that passed all
    assert [(r.reached, r.passed) for r in rows] == [(5, 4), (4, 3), (3, 3), (3, 2)]
    for r in rows[:3]:
        i = r.index
        errs = [abs(s["switch_errors_m"][i]) for s in SUMMARIES if s["switch_errors_m"][i] is not None]
        assert r.abs_switch_error_m == percentile_summary(errs)
        assert r.abs_switch_error_m["p50"] == pytest.approx(np.percentile(errs, 50), abs=1e-6)
        assert r.abs_switch_error_m["p99"] == pytest.approx(np.percentile(errs, 99), abs=1e-6)
        assert r.ci95 == wilson_interval(r.passed, r.reached)
    assert rows[0].failed_here == {"jam": 1} and rows[1].failed_here == {"wrong_turn": 1}
    assert rows[3].type == "end" and rows[3].failed_here == {"hit_end": 1}


def test_per_configuration_prefers_a_richer_configurations_field():
    s = _summary(9, 0, [0.001, 0.002, None], failure="stuck")
    s["configurations"] = [{"index": 0, "passed": True, "switch_error_m": 0.004},
                           {"index": 1, "passed": False, "reached": True}]
    rows = rd.per_configuration([s], None)
    assert [(r.reached, r.passed) for r in rows[:3]] == [(1, 1), (1, 0), (0, 0)]
    assert rows[0].abs_switch_error_m["p50"] == 0.004 and rows[1].abs_switch_error_m["p50"] == 0.002
    assert rows[1].failed_here == {"stuck": 1}


def test_worst_runs_come_first_with_their_command(tmp_path):
    worst = rd.worst_runs(SUMMARIES, tmp_path / "mission.yaml")
    assert [w.seed for w in worst] == [2, 3, 4, 1, 0]
    assert worst[0].outcome == "FAILED" and worst[0].reason == "wrong_turn"
    assert worst[0].max_abs_switch_error_m == 0.5
    assert worst[0].command == (f"pipebot simulate {tmp_path / 'mission.yaml'} --seed 2 --particles 1000 "
                                "--out runs/m-seed-2")


def test_campaign_folder(runs):
    c = rd.load_report_data(runs["camp"])
    assert isinstance(c, rd.CampaignData)
    agg = json.loads((runs["camp"] / "aggregate.json").read_text())
    assert c.n_runs == agg["runs_completed"] == 3 and c.n_success == agg["success"]["count"]
    assert c.success_ci95 == pytest.approx((agg["success"]["ci95_low"], agg["success"]["ci95_high"]), abs=1e-6)
    assert c.failures == agg["failures"]
    (row, end) = c.config_rows
    assert (row.type, row.action) == ("tee", "turn_right") and end.type == "end"
    assert row.abs_switch_error_m == agg["metrics"]["abs_switch_error_m"]
    summaries = [json.loads(p.read_text()) for p in sorted((runs["camp"] / "runs").glob("seed-*/summary.json"))]
    np.testing.assert_array_equal(c.localization_max_error_m, [s["localization_max_error_m"] for s in summaries])
    np.testing.assert_array_equal(c.switch_errors_by_type_m["tee"], [s["switch_errors_m"][0] for s in summaries])
    ok = [s for s in summaries if s["success"]]
    np.testing.assert_allclose(c.wh_per_km, [s["energy_wh"] / (s["truth_route_length_m"] / 1000) for s in ok])
    assert c.header.outcome == f"{c.n_success} / 3 runs succeeded"
    assert all(w.command.startswith(f"pipebot simulate {runs['camp'] / 'mission.yaml'} --seed ") for w in c.worst)


def test_interrupted_campaign_without_aggregate(runs, tmp_path):
    camp = _copy(runs["camp"], tmp_path / "camp")
    (camp / "aggregate.json").unlink()
    (camp / "runs" / "seed-000001" / "summary.json").unlink()
    c = rd.load_report_data(camp)
    assert c.n_runs == 2 and c.seeds == (0, 2)
    assert any("no aggregate.json" in n for n in c.notes) and any("without a summary.json" in n for n in c.notes)


def test_campaign_with_an_incompatible_run_is_refused(runs, tmp_path):
    camp = _copy(runs["camp"], tmp_path / "camp")
    p = camp / "runs" / "seed-000002" / "summary.json"
    s = json.loads(p.read_text())
    s["pipebot_version"] = "0.0.9"
    p.write_text(json.dumps(s))
    with pytest.raises(PipebotError, match="seed-000002.*incompatible version"):
        rd.load_report_data(camp)


def test_suite_of_campaigns(runs, tmp_path):
    suite = tmp_path / "suite"
    suite.mkdir()
    _copy(runs["camp"], suite / "a")
    _copy(runs["camp"], suite / "b")
    s = rd.load_report_data(suite)
    assert isinstance(s, rd.SuiteData) and [c.folder.name for c in s.campaigns] == ["a", "b"]
    assert s.header.outcome.endswith("/ 6 runs succeeded")


def test_read_columns_equals_read_timeseries(runs):
    for run in (runs["tee"], runs["lab"]):
        ours = rd.read_columns(run / "timeseries.parquet")
        theirs = read_timeseries(run / "timeseries.parquet")
        assert set(ours) == set(theirs)
        for name, values in theirs.items():
            assert ours[name].dtype == values.dtype
            np.testing.assert_array_equal(ours[name], values)


def test_folder_kind(runs, tmp_path):
    assert rd.folder_kind(runs["tee"]) == "run" and rd.folder_kind(runs["camp"]) == "campaign"
    assert rd.folder_kind(tmp_path) is None and rd.folder_kind(tmp_path / "nothing") is None
    _copy(runs["camp"], tmp_path / "suite" / "a")
    assert rd.folder_kind(tmp_path / "suite") == "suite"


def test_the_run_table_names_every_field_the_simulator_writes():
    """Every field of today's summary has a labelled row (a raw key is for a newer pipebot's)."""
    summary = {"success": True, "pipebot_version": "0.1.0", "final_estimate_std_m": 0.0023,
               "disturbances": True, "seed": 3, "newer_field": 1}
    rows = dict(rd.run_table(summary, None))
    assert rows["final belief spread (1σ)"] == "2.3 mm"
    assert rows["world disturbances"].startswith("on")
    assert "final_estimate_std_m" not in rows and "disturbances" not in rows
    assert rows["newer_field"] == "1"

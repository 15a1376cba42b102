"""`pipebot simulate`: run a mission in closed loop and write its results."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from pipebot.cli.app import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    app,
    command,
    emit_json,
    stderr_console,
    stdout_console,
)

MissionArg = Annotated[Path, typer.Argument(help="Mission file (YAML).", show_default=False)]


@app.command("simulate")
@command
def simulate_cmd(
    mission: MissionArg,
    seed: Annotated[int, typer.Option(help="Random seed (the run is reproducible from it).", min=0)] = 0,
    particles: Annotated[int | None, typer.Option(help="Number of particles (overrides the mission).", min=10)] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder (default runs/<mission>-<UTC time>/).")] = None,
    force: Annotated[bool, typer.Option(help="Overwrite an existing output folder.")] = False,
    strict: Annotated[bool, typer.Option(help="Exit 1 when the mission fails.")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print only the summary JSON on stdout.")] = False,
    gains: Annotated[Path | None, typer.Option(help="Controller gains file (from `pipebot tune --out`).")] = None,
    rrd: Annotated[Path | None, typer.Option(help="Also write a Rerun recording to this file.")] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Stream to a Rerun viewer (spawned unless --rerun-addr).")] = False,
    rerun_addr: Annotated[str | None, typer.Option(help="Connect to a running Rerun viewer at this address.")] = None,
    no_output: Annotated[bool, typer.Option("--no-output", help="Write no files (summary only).")] = False,
) -> None:
    """Simulate the mission: dynamics, two-phase controller, sensors, particle filter, supervisor."""
    from pipebot.io import results
    from pipebot.io.mission_file import load_mission, plan_loaded

    loaded = load_mission(mission)
    if gains is not None:
        from pipebot.io.gains import apply_gains_file

        loaded = apply_gains_file(loaded, gains)
    plan = plan_loaded(loaded)
    run_dir = None
    if not no_output:
        run_dir = out if out is not None else results.default_run_dir(plan.mission.name)
        results.prepare_run_dir(run_dir, force)
    if rrd is not None:
        from pipebot.cli.app import refuse_overwrite

        refuse_overwrite(rrd, force)

    from pipebot.core.simulate import Simulation

    err = stderr_console()
    if not json_out:
        for w in plan.warnings:
            err.print(w.format(), style="yellow", markup=False, soft_wrap=True)
    from pipebot.io.cache import map_range_table

    sim = Simulation(plan, seed=seed, n_particles=particles, mission_text=loaded.text,
                     map_table=map_range_table(plan))
    interrupted = False
    t0 = time.perf_counter()
    try:
        _run_with_progress(sim, err)
    except KeyboardInterrupt:
        interrupted = True
    result = sim.result(wall_time_s=time.perf_counter() - t0, interrupted=interrupted)
    if run_dir is not None:
        results.write_run(run_dir, result, loaded.text)
    if rrd is not None or rerun or rerun_addr:
        from pipebot.viz.recording import write_recording

        write_recording(result, path=rrd, spawn=rerun and rerun_addr is None, connect_addr=rerun_addr,
                        mission=plan.mission)
    summary = result.summary
    if json_out:
        emit_json(summary)
    else:
        _print_summary(summary, run_dir)
    if interrupted:
        raise typer.Exit(EXIT_INTERRUPTED)
    if strict and not summary["success"]:
        raise typer.Exit(EXIT_FAILED)


def _run_with_progress(sim, console) -> None:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("[bold]simulating"), BarColumn(), TextColumn("{task.fields[what]}"),
               TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True, disable=not console.is_terminal) as prog:
        task = prog.add_task("sim", total=1.0, what="")
        while not sim.done:
            sim.run(sim_seconds=20.0)
            prog.update(task, completed=sim.progress,
                        what=f"t = {sim.t_s:7.1f} s  s = {sim.s_m:8.2f} m  CT {sim.ct_index + 1}/{sim.n_ct}")


def _print_summary(summary: dict, run_dir) -> None:
    from rich.table import Table

    out = stdout_console()
    ok = summary["success"]
    t = Table(title=f"{summary['mission']}: {'SUCCESS' if ok else 'FAILED'}"
              + ("" if ok else f" ({summary['failure']})"), title_justify="left", show_header=False)
    t.add_column("metric")
    t.add_column("value", justify="right")
    rows = [
        ("reached goal", summary["reached_goal"]),
        ("configurations passed", f"{summary['configurations_passed']} / {summary['configurations_total']}"),
        ("wrong turns", summary["wrong_turns"]),
        ("final distance to end [m]", summary["final_distance_to_end_m"]),
        ("localization RMSE [m]", summary["localization_rmse_m"]),
        ("localization max error [m]", summary["localization_max_error_m"]),
        ("settling time [s]", summary["stabilization_settling_time_s"]),
        ("max |phi|, |psi| [deg]", f"{_fmt(summary['max_abs_phi_deg'])}, {_fmt(summary['max_abs_psi_deg'])}"),
        ("speed tracking RMSE [m/s]", summary["velocity_tracking_rmse_m_per_s"]),
        ("energy [Wh]", summary["energy_wh"]),
        ("simulated time [s]", summary["sim_time_s"]),
        ("wall time [s]", summary["wall_time_s"]),
        ("real-time factor", summary["realtime_factor"]),
        ("seed", summary["seed"]),
    ]
    for k, v in rows:
        t.add_row(k, _fmt(v))
    out.print(t)
    if run_dir is not None:
        out.print(f"results in {run_dir}/")


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)

"""`pipebot simulate`: run a mission in closed loop and write its results."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from pipebot.cli.app import (
    app,
    command,
    emit_json,
    not_an_option,
    stderr_console,
    stdout_console,
)
from pipebot.errors import PipebotError

MissionArg = Annotated[Path, typer.Argument(help="Mission file (YAML).", show_default=False)]


@app.command("simulate")
@command
def simulate_cmd(
    mission: MissionArg,
    seed: Annotated[int, typer.Option(help="Random seed (the run is reproducible from it; a campaign's first).", min=0)] = 0,
    particles: Annotated[int | None, typer.Option(
        help="Number of particles (overrides the mission; at most the mission file's bound, "
             "10 000 000, and what the memory holds).", min=10)] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder (default runs/<mission>-<UTC time>-<random>/).",
                                             callback=not_an_option)] = None,
    force: Annotated[bool, typer.Option(help="Replace an existing output folder, once the new run is complete.")] = False,
    strict: Annotated[bool, typer.Option(help="Exit 1 when the mission fails (a campaign: any run).")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print only the summary JSON on stdout (a campaign: the aggregate).")] = False,
    gains: Annotated[Path | None, typer.Option(help="Controller gains file (from `pipebot tune --out`).",
                                               callback=not_an_option)] = None,
    rrd: Annotated[Path | None, typer.Option(help="Also write a Rerun recording to this file.",
                                             callback=not_an_option)] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Stream to a Rerun viewer (spawned unless --rerun-addr).")] = False,
    rerun_addr: Annotated[str | None, typer.Option(help="Connect to a running Rerun viewer at HOST:PORT.")] = None,
    no_output: Annotated[bool, typer.Option("--no-output", help="Write no files (summary only).")] = False,
    runs: Annotated[int, typer.Option(help="Monte Carlo: number of runs, seeds --seed, --seed + 1, ...", min=1)] = 1,
    jobs: Annotated[int, typer.Option(help="Monte Carlo: worker processes (1: in this process).", min=1)] = 1,
    scheduler: Annotated[str | None, typer.Option(help="Monte Carlo on a Dask scheduler at this address "
                                                  "(needs pipebot[dask]; --jobs is then ignored).")] = None,
    timeseries: Annotated[bool, typer.Option("--timeseries", help="Monte Carlo: also write each run's "
                                             "time series and events.")] = False,
) -> None:
    """Simulate the mission: dynamics, two-phase controller, sensors, particle filter, supervisor.

    With --runs M (or --scheduler) it is a Monte Carlo campaign: M seeds, one summary per run
    under OUT/runs/seed-NNNNNN/ and OUT/aggregate.json (success rate with a 95 % interval,
    failures, percentiles); --json prints the aggregate (docs/campaigns.md).
    """
    from pipebot.io import run as orchestration

    planned = orchestration.load_planned(mission, gains)
    err = stderr_console()
    if runs > 1 or scheduler is not None:
        if rrd is not None or rerun or rerun_addr:
            raise PipebotError("--rrd, --rerun and --rerun-addr record a single run; for a campaign, "
                               "use --timeseries and then `pipebot view OUT/runs/seed-NNNNNN`")
        _compile_notice(err)
        _campaign(planned, seed=seed, runs=runs, jobs=jobs, scheduler=scheduler, particles=particles,
                  out=out, force=force, strict=strict, json_out=json_out, timeseries=timeseries,
                  no_output=no_output, err=err)
        return
    if not json_out:
        _warn(planned, err)
    _compile_notice(err)
    with _sim_progress(err) as progress:
        outcome = orchestration.simulate_mission(
            planned, seed=seed, n_particles=particles, out=out, force=force, write=not no_output,
            rrd=rrd, rerun=rerun, rerun_addr=rerun_addr, on_progress=progress, handle_sigterm=True)
    if json_out:
        emit_json(outcome.summary)
    else:
        _print_summary(outcome.summary, outcome.run_dir)
    _report_interrupt(outcome, err, f"interrupted at t = {outcome.summary['sim_time_s']:g} s")
    code = outcome.exit_code(strict=strict)
    if code:
        raise typer.Exit(code)


def _warn(planned, err) -> None:
    for w in planned.plan.warnings:
        err.print(w.format(), style="yellow", markup=False, soft_wrap=True)


def _report_interrupt(outcome, err, what: str) -> None:
    """Say where an interrupted run's results are (and that --force kept the previous run)."""
    if outcome.signum is None:
        return
    if outcome.kept_previous is not None:
        what += (f"; {outcome.kept_previous}/ still holds the previous run, this one's partial results "
                 f"are in {outcome.run_dir}/")
    elif outcome.run_dir is not None:
        what += f"; the partial results are in {outcome.run_dir}/"
    err.print(what, style="yellow", markup=False, soft_wrap=True)


def _campaign(planned, *, seed: int, runs: int, jobs: int, scheduler: str | None, particles: int | None,
              out: Path | None, force: bool, strict: bool, json_out: bool, timeseries: bool,
              no_output: bool, err) -> None:
    """`simulate --runs M --jobs J [--scheduler ADDRESS]`: a Monte Carlo campaign."""
    from pipebot.io.run import run_campaign_to

    if not json_out:
        _warn(planned, err)
    with _campaign_progress(runs, err) as (started, done):
        outcome = run_campaign_to(planned, runs=runs, seed=seed, jobs=jobs, scheduler=scheduler,
                                  n_particles=particles, out=out, force=force, write=not no_output,
                                  timeseries=timeseries, on_started=started, on_result=done,
                                  handle_sigterm=True)
    agg = outcome.aggregate
    if json_out:
        emit_json(agg)
    else:
        _print_aggregate(agg, outcome.run_dir)
    _report_interrupt(outcome, err, f"interrupted: {agg['runs_completed']} of {agg['runs_requested']} "
                      "runs finished")
    code = outcome.exit_code(strict=strict)
    if code:
        raise typer.Exit(code)


@contextmanager
def _campaign_progress(total: int, console):
    """A rich progress bar on stderr (when a terminal): (on_started, on_result) callbacks."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[what]}"), TimeElapsedColumn(), TimeRemainingColumn())
    tally = {"ok": 0, "failed": 0}
    with Progress(*columns, console=console, transient=True, disable=not console.is_terminal) as prog:
        task = prog.add_task("starting the workers", total=total, what="")

        def started(executor) -> None:  # the clock and the ETA from the first run on
            n = executor.workers
            prog.reset(task, total=total, what="",
                       description=f"campaign ({executor.kind}, {n} worker{'s' if n != 1 else ''})")

        def done(output) -> None:
            tally["ok" if output.summary["success"] else "failed"] += 1
            prog.update(task, advance=1, what=f"{tally['ok']} ok, {tally['failed']} failed")

        yield started, done


def _print_aggregate(agg: dict, run_dir) -> None:
    from rich.table import Table

    out = stdout_console()
    s = agg["success"]
    rate = "—" if s["rate"] is None else (f"{100 * s['rate']:.1f} % "
                                          f"(95 % CI {100 * s['ci95_low']:.1f}-{100 * s['ci95_high']:.1f} %)")
    t = Table(title=f"{agg['mission']}: {s['count']} / {agg['runs_completed']} runs succeeded"
              + (f" (of {agg['runs_requested']} asked)" if agg["interrupted"] else ""),
              title_justify="left")
    t.add_column("metric")
    for col in ("n", "p50", "p90", "p99", "max"):
        t.add_column(col, justify="right")
    for name, m in agg["metrics"].items():
        t.add_row(name, str(m["n"]), *(_fmt(m[c]) for c in ("p50", "p90", "p99", "max")))
    out.print(t)
    out.print(f"success rate: {rate}")
    if agg["failures"]:
        out.print("failures: " + ", ".join(f"{k} {v}" for k, v in agg["failures"].items()), markup=False)
    c = agg["campaign"]
    out.print(f"seeds {agg['first_seed']}-{agg['last_seed']}, {c['executor']} x {c['workers']}, "
              f"{_fmt(c['wall_time_s'])} s", markup=False)
    if run_dir is not None:
        out.print(f"results in {run_dir}/")


def _compile_notice(console) -> None:
    """Say on stderr why the first run of a new pipebot build waits (numba compiles its kernels)."""
    from pipebot.core._jit import kernels_cached

    if not kernels_cached():
        console.print("compiling the simulator's kernels for this version of pipebot: once, up to a "
                      "minute; later runs load them in about two seconds", style="dim", highlight=False)


@contextmanager
def _sim_progress(console):
    """A rich progress bar on stderr (when a terminal); yields the on_progress callback."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("[bold]simulating"), BarColumn(), TextColumn("{task.fields[what]}"),
               TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True, disable=not console.is_terminal) as prog:
        task = prog.add_task("sim", total=1.0, what="")

        def update(p) -> None:  # CT numbers for people are 1-based: CT1 ... CTn
            prog.update(task, completed=p.fraction,
                        what=f"t = {p.t_s:7.1f} s  s = {p.s_m:8.2f} m  CT{min(p.ct_index + 1, p.n_ct)} of {p.n_ct}")

        yield update


def _print_summary(summary: dict, run_dir) -> None:
    from rich.markup import escape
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
        t.add_row(escape(k), escape(_fmt(v)))
    out.print(t)
    if run_dir is not None:
        out.print(f"results in {run_dir}/")


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)

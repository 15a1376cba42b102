"""Running a mission, or a Monte Carlo campaign of it, into a run folder.

This is the orchestration behind ``pipebot simulate``, for Python callers as well: it checks the
options, claims the run folder before anything runs (so a folder in use, a read-only folder or a
bad option is an error at once), runs the simulation with an optional progress callback, writes
the results (every file complete or absent, ``--force`` swapping the new run in only at the end)
and returns them. It prints nothing: progress goes to the callback, problems are raised as
:class:`~pipebot.errors.PipebotError`.

Ctrl-C (and SIGTERM, with ``handle_sigterm``) stops the simulation or the campaign and still
writes a consistent partial run: every file complete, the summary with ``failure:
"interrupted"``, a campaign's ``aggregate.json`` with ``interrupted: true``
(:mod:`pipebot.io.interrupts`).

Everything here that builds a simulation goes through :func:`new_simulation`, the one place that
imports the core's simulation loop.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pipebot.errors import PipebotError
from pipebot.io import results
from pipebot.io.interrupts import InterruptGuard, holding

#: peak bytes the particle filter allocates per particle (tracemalloc, bend-90, 2e5 and 1e6
#: particles: 227 B; rounded up): the estimate checked against the memory available
FILTER_BYTES_PER_PARTICLE = 240
#: simulated seconds of one step of the loop: a signal stops the run (and progress is reported)
#: between two steps; stepping does not change the numbers
STEP_SIM_S = 1.0


def new_simulation(plan, **kwargs):
    """``Simulation(plan, **kwargs)``: the one place that imports the core's simulation loop.

    Built with signals held (:func:`pipebot.io.interrupts.holding`): it compiles or loads
    numba kernels, which an exception would leave broken.
    """
    from pipebot.core.loop.simulation import Simulation

    with holding():
        return Simulation(plan, **kwargs)


def advance(sim, sim_seconds: float | None = None, on_step: Callable[[object], None] | None = None) -> None:
    """Run ``sim`` for ``sim_seconds`` (None: to its end) in steps of :data:`STEP_SIM_S`.

    Each step runs with signals held; a signal raises between steps (KeyboardInterrupt), where the
    simulation is consistent. ``on_step(sim)`` is called after each step.
    """
    t_end = math.inf if sim_seconds is None else sim.t_s + sim_seconds
    while not sim.done and sim.t_s < t_end:
        with holding():
            sim.run(sim_seconds=min(STEP_SIM_S, t_end - sim.t_s))
        if on_step is not None:
            on_step(sim)


# ----------------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class PlannedMission:
    """A mission file as loaded (``loaded.text`` is what is run) and its plan."""

    loaded: object  # pipebot.io.mission_file.LoadedMission
    plan: object  # pipebot.core.planning.Plan

    @property
    def mission(self):
        return self.plan.mission


def load_planned(mission: str | Path, gains: str | Path | None = None) -> PlannedMission:
    """Load a mission file, overlay a gains file on it (``--gains``) and plan it."""
    from pipebot.io.mission_file import load_mission, plan_loaded

    loaded = load_mission(mission)
    if gains is not None:
        from pipebot.io.gains import apply_gains_file

        loaded = apply_gains_file(loaded, gains)
    return PlannedMission(loaded, plan_loaded(loaded))


def max_particles() -> int:
    """The largest particle count a mission file accepts (``filter.n_particles``'s bound)."""
    from pipebot.mission.filter import FilterConfig

    field = FilterConfig.model_fields["n_particles"]
    return int(next(m.le for m in field.metadata if getattr(m, "le", None) is not None))


def available_memory_bytes() -> int | None:
    """Memory the system can give without swapping (Linux ``MemAvailable``), None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_particles(n_particles: int, *, runs_at_once: int = 1) -> None:
    """Refuse a particle count above the mission schema's bound or the memory available.

    ``runs_at_once`` filters are alive together (a campaign's workers).
    """
    cap = max_particles()
    if n_particles > cap:
        raise PipebotError(f"{n_particles} particles is more than the {cap:,} a mission allows "
                           "(filter.n_particles)")
    need = n_particles * FILTER_BYTES_PER_PARTICLE * runs_at_once
    have = available_memory_bytes()
    if have is not None and need > have:
        raise PipebotError(f"{n_particles:,} particles need about {need / 2**30:.1f} GiB "
                           f"({FILTER_BYTES_PER_PARTICLE} bytes each"
                           + (f", {runs_at_once} runs at once" if runs_at_once > 1 else "")
                           + f"), more than the {have / 2**30:.1f} GiB of memory available")


def check_rerun_addr(addr: str) -> str:
    """``host:port`` (port 1-65535) or a ``rerun+http(s)://host:port/...`` URL; PipebotError if not."""
    from urllib.parse import urlsplit

    url = addr if "://" in addr else f"rerun+http://{addr}"
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        port = None
    else:
        if parts.scheme not in ("rerun+http", "rerun+https", "rerun") or not parts.hostname:
            port = None
    if port is None or port < 1:
        raise PipebotError(f"--rerun-addr {addr!r} is not HOST:PORT (port 1-65535) or a "
                           "rerun+http://HOST:PORT/proxy URL")
    return addr


def check_display() -> None:
    """``--rerun`` spawns a viewer window: refuse before the run when there is no display."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise PipebotError("--rerun spawns the Rerun viewer, which needs a display (DISPLAY and "
                           "WAYLAND_DISPLAY are not set); write a recording with --rrd FILE and "
                           "open it with `rerun FILE`, or stream to a viewer with --rerun-addr")


def _raised_by_rerun(exc: BaseException) -> bool:
    """Whether the innermost frame of ``exc`` is in the rerun package (a connection, not our bug)."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and f"{os.sep}rerun{os.sep}" in tb.tb_frame.f_code.co_filename


# -------------------------------------------------------------------------------- one run


@dataclass(frozen=True)
class SimProgress:
    """Where a running simulation is (for a progress display)."""

    fraction: float  # 0..1
    t_s: float
    s_m: float
    ct_index: int  # 0-based index of the CT entry the supervisor works on
    n_ct: int


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`simulate_mission` did.

    ``run_dir`` is where the run's files are (None: nothing written). An interrupted run that
    was to replace an old one (``force``) leaves the old one in place and is written beside it:
    ``kept_previous`` is then the old run's folder. ``signum`` is the signal received (SIGINT or
    SIGTERM; None: none); ``interrupted`` says whether it cut the simulation short.
    """

    result: object  # pipebot.core.loop.result.SimulationResult
    run_dir: Path | None
    interrupted: bool
    signum: int | None = None
    kept_previous: Path | None = None
    recording: object = None  # pipebot.viz.recording.RecordingInfo

    @property
    def summary(self) -> dict:
        return self.result.summary

    def exit_code(self, *, strict: bool = False) -> int:
        """128 + the signal if one came; else 1 for a failed mission with ``strict``; else 0."""
        if self.signum is not None:
            return 128 + self.signum
        return 1 if strict and not self.summary["success"] else 0


def simulate_mission(
    planned: PlannedMission,
    *,
    seed: int = 0,
    n_particles: int | None = None,
    out: str | Path | None = None,
    force: bool = False,
    write: bool = True,
    rrd: str | Path | None = None,
    rerun: bool = False,
    rerun_addr: str | None = None,
    on_progress: Callable[[SimProgress], None] | None = None,
    handle_sigterm: bool = False,
) -> RunOutcome:
    """Simulate a planned mission once and write its run folder.

    Parameters
    ----------
    planned : PlannedMission
        From :func:`load_planned`.
    seed : int
        Seed of every random stream of the run.
    n_particles : int, optional
        Overrides the mission's ``filter.n_particles`` (checked against its bound and the memory).
    out : path, optional
        The run folder (default ``runs/<mission slug>-<UTC time>-<random>/``); an existing one
        must be empty unless ``force``.
    force : bool
        Replace an existing run folder (or ``rrd`` file) once the new run is complete.
    write : bool
        False: write no run folder (``--no-output``).
    rrd, rerun, rerun_addr
        Also record the run: to an .rrd file, a spawned viewer, a running viewer at an address.
    on_progress : callable, optional
        Called with a :class:`SimProgress` every :data:`STEP_SIM_S` simulated seconds.
    handle_sigterm : bool
        Treat SIGTERM like Ctrl-C for the duration of the call (main thread only).

    Raises
    ------
    PipebotError
        A bad option, a folder that cannot be claimed or written, a recording that fails.
    KeyboardInterrupt
        (:class:`~pipebot.io.interrupts.Interrupted`) only when interrupted before the
        simulation started: nothing is written then.
    """
    plan, loaded = planned.plan, planned.loaded
    _check_recording(rrd, rerun, rerun_addr, force)
    check_particles(n_particles or plan.mission.filter.n_particles)
    with InterruptGuard(sigterm=handle_sigterm) as guard:
        folder = results.claim_run_dir(None if out is None else Path(out), plan.mission.name,
                                       force=force) if write else None
        try:
            with guard.interruptible():
                sim = new_simulation(plan, seed=seed, n_particles=n_particles, mission_text=loaded.text,
                                     map_table=_map_table_warming_up(plan))
                interrupted = False
                t0 = time.perf_counter()
                try:
                    advance(sim, on_step=None if on_progress is None else lambda s: on_progress(
                        SimProgress(s.progress, s.t_s, s.s_m, s.ct_index, s.n_ct)))
                except KeyboardInterrupt:
                    interrupted = True
            # from here on a signal waits until the files are written
            result = sim.result(wall_time_s=time.perf_counter() - t0, interrupted=interrupted)
            run_dir = kept = None
            if folder is not None:
                results.write_run(folder.work, result, loaded.text)
                run_dir, kept = folder.finish(complete=not interrupted)
        except BaseException:
            if folder is not None:
                folder.discard()
            raise
        recording = _record(result, plan, rrd, rerun, rerun_addr, run_dir) \
            if rrd is not None or rerun or rerun_addr else None
        signum = guard.signum if guard.signum is not None else (signal.SIGINT if interrupted else None)
    return RunOutcome(result, run_dir, interrupted, signum, kept, recording)


def _map_table_warming_up(plan):
    """The map's range table; on a build whose kernels are not cached yet, the tick loop compiles in
    a second process meanwhile, and the filter's here after the table (:mod:`pipebot.io.warmup`)."""
    from pipebot.io import warmup
    from pipebot.io.cache import map_range_table

    warm = warmup.start()
    try:
        table = map_range_table(plan)
        if warm.running:
            from pipebot.core.localization import kernels

            with holding():  # a kernel being compiled is not interrupted (pipebot.io.interrupts)
                kernels.compile_all()
        warm.wait()
    except BaseException:  # an error or Ctrl-C: the second process is not waited for
        warm.kill()
        raise
    return table


def _check_recording(rrd, rerun: bool, rerun_addr: str | None, force: bool) -> None:
    if rerun_addr is not None:
        check_rerun_addr(rerun_addr)
    elif rerun:
        check_display()
    if rrd is not None:
        rrd = Path(rrd)
        if rrd.exists() and not force:
            raise PipebotError(f"{rrd} exists; pass --force to overwrite it")
        results.check_writable(rrd.parent)


def _record(result, plan, rrd, rerun: bool, rerun_addr: str | None, run_dir: Path | None):
    """Write the recording (the .rrd complete or absent); rerun's connection errors are PipebotError."""
    from pipebot.viz.recording import write_recording

    kwargs = dict(spawn=rerun and rerun_addr is None, connect_addr=rerun_addr, mission=plan.mission)
    where = f" (the run itself is in {run_dir})" if run_dir is not None else ""
    try:
        if rrd is None:
            return write_recording(result, **kwargs)
        with results.atomic_path(Path(rrd)) as tmp:
            info = write_recording(result, path=tmp, **kwargs)
        return info.__class__(**{**info.__dict__, "path": Path(rrd)})
    except PipebotError as exc:
        raise PipebotError(f"{exc}{where}") from None
    except RuntimeError as exc:
        if not _raised_by_rerun(exc):
            raise
        raise PipebotError(f"cannot send the recording to the Rerun viewer: {exc}{where}") from None


# ------------------------------------------------------------------------------- campaigns


@dataclass(frozen=True)
class CampaignOutcome:
    """What :func:`run_campaign_to` did: the aggregate, the runs, where they were written."""

    aggregate: dict
    campaign: object  # pipebot.io.campaign.CampaignResult
    run_dir: Path | None
    signum: int | None = None
    kept_previous: Path | None = None

    @property
    def interrupted(self) -> bool:
        return self.campaign.interrupted

    def exit_code(self, *, strict: bool = False) -> int:
        """128 + the signal if one came; else 1 for any failed run with ``strict``; else 0."""
        if self.signum is not None:
            return 128 + self.signum
        a = self.aggregate
        return 1 if strict and a["success"]["count"] < a["runs_completed"] else 0


def run_campaign_to(
    planned: PlannedMission,
    *,
    runs: int,
    seed: int = 0,
    jobs: int = 1,
    scheduler: str | None = None,
    n_particles: int | None = None,
    out: str | Path | None = None,
    force: bool = False,
    write: bool = True,
    timeseries: bool = False,
    on_started: Callable[[object], None] | None = None,
    on_result: Callable[[object], None] | None = None,
    handle_sigterm: bool = False,
) -> CampaignOutcome:
    """Run a Monte Carlo campaign (seeds ``seed .. seed + runs - 1``) into a campaign folder.

    The folder (docs/campaigns.md) gets ``mission.yaml``, ``runs/seed-NNNNNN/`` as each run
    finishes (complete or absent: written to a temporary folder and renamed) and
    ``aggregate.json``, always, also when interrupted. Options as :func:`simulate_mission`;
    ``jobs``/``scheduler`` as :func:`pipebot.io.campaign.make_executor`; ``timeseries`` keeps
    every run's time series, events and particles. ``on_started(executor)`` is called when the
    workers are ready, ``on_result(RunOutput)`` after each run is written.
    """
    from pipebot.io import campaign as cp
    from pipebot.io.cache import map_range_table

    plan, loaded = planned.plan, planned.loaded
    seeds = cp.campaign_seeds(seed, runs)
    workers = min(jobs, runs) if scheduler is None else 1
    check_particles(n_particles or plan.mission.filter.n_particles, runs_at_once=workers)
    # a missing extra or an unreachable scheduler: an error now, before anything is written
    executor = cp.make_executor(jobs=min(jobs, runs), scheduler=scheduler)
    with InterruptGuard(sigterm=handle_sigterm) as guard:
        folder = None
        try:
            if write:
                folder = results.claim_run_dir(None if out is None else Path(out), plan.mission.name,
                                               force=force)
                results.write_text_atomic(folder.work / "mission.yaml", loaded.text)
                (folder.work / "runs").mkdir()
            with guard.interruptible():
                table = map_range_table(plan)
        except BaseException:
            executor.close(cancel=True)  # a connected Dask client, before run_campaign owns it
            if folder is not None:
                folder.discard()
            raise
        options = cp.RunOptions(n_particles=n_particles, keep_timeseries=timeseries and folder is not None)
        context = cp.WorkerContext(loaded.text, options, table, loaded.file)

        def done(output) -> None:
            if folder is not None:
                results.write_run_atomic(folder.work / "runs" / cp.run_dir_name(output.seed),
                                         lambda d: _write_campaign_run(d, output, loaded.text))
            if on_result is not None:
                on_result(output)

        try:
            with guard.interruptible():
                result = cp.run_campaign(context, seeds, executor, on_result=done, guard=guard,
                                         on_started=None if on_started is None else lambda: on_started(executor))
            # from here on a signal waits until the aggregate is written
            agg = cp.aggregate(result.summaries, seeds=seeds, interrupted=result.interrupted, campaign={
                "executor": result.executor, "workers": result.workers,
                "scheduler": scheduler, "startup_s": round(result.startup_s, 3),
                "wall_time_s": round(result.wall_time_s, 3), "shutdown_s": round(result.shutdown_s, 3),
                "workers_started": getattr(executor, "workers_started", None),
                "worker_ready_s": list(getattr(executor, "worker_ready_s", [])) or None,
            })
            run_dir = kept = None
            if folder is not None:
                results.write_summary(folder.work / "aggregate.json", agg)
                run_dir, kept = folder.finish(complete=not result.interrupted)
        except BaseException:
            if folder is not None:
                folder.discard()
            raise
        signum = guard.signum if guard.signum is not None else (signal.SIGINT if result.interrupted else None)
    return CampaignOutcome(agg, result, run_dir, signum, kept)


def _write_campaign_run(folder: Path, output, mission_text: str) -> None:
    if output.result is not None:
        results.write_run(folder, output.result, mission_text)
    else:
        results.write_summary(folder / "summary.json", output.summary)


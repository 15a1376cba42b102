"""Monte Carlo campaigns: one mission, many seeds, run in parallel, summarised (docs/campaigns.md).

A campaign runs the closed-loop simulation (:func:`pipebot.io.run.new_simulation`) of one
mission for the seeds ``first_seed, first_seed + 1, ...`` and aggregates the runs' summaries:
success rate with a 95 % Wilson interval, failure reasons counted, percentiles of the
localization error, the switch error, the mission time and the energy.

The pieces are kept apart so that a campaign can be handed to any engine that maps a function
over inputs:

- :func:`run_once` is the unit of work, a pure function of (mission text, seed, options) and the
  map's range table: it returns the run's summary (and, if asked, its time series). Two calls with
  the same arguments give the same summary, apart from ``wall_time_s`` / ``realtime_factor``,
  in whatever process or machine they run.
- :class:`WorkerContext` is what every run of a campaign shares (the mission text, the options,
  the range table, which costs seconds to compute and depends only on the plan): it is computed
  once in the parent and shipped once per worker (a process pool's initializer, Dask's
  ``scatter``), not once per run.
- a :class:`CampaignExecutor` says where the runs go: :class:`InlineExecutor` (this process),
  :class:`ProcessExecutor` (local worker processes, ``spawn`` context: numba's threads and
  ``fork`` do not mix) or :class:`DaskExecutor` (a Dask distributed scheduler; optional extra
  ``pipebot[dask]``, imported only when used). Its futures are :class:`concurrent.futures.Future`.
- :func:`run_campaign` keeps the executor busy, hands every finished run to a callback (the CLI
  writes it at once) and stops submitting on Ctrl-C, returning what finished.
- :func:`aggregate` turns the summaries into the campaign's aggregate (pure).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import math
import multiprocessing
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipebot.core.outcomes import SAFE_STOPS
from pipebot.errors import PipebotError
from pipebot.io.interrupts import InterruptGuard

#: two-sided 95 % standard normal quantile, Phi^-1(0.975)
Z_95 = 1.959963984540054
#: the percentiles reported for every metric of the aggregate
PERCENTILES = (50, 90, 99)
#: summary fields that measure the machine, not the run (they differ between identical runs)
TIMING_FIELDS = ("wall_time_s", "realtime_factor")
#: simulated seconds a worker runs at start-up to load the compiled kernels (not part of any run)
WARM_UP_SIM_S = 0.5
#: how long a worker waits for the others to be warm before it starts taking runs anyway
WARM_UP_TIMEOUT_S = 600.0
#: ``--jobs J`` starts worker processes only for a campaign whose estimated compute is at least this
#: long: a worker takes 2-4 s to start here and ~0.3 s to stop, so a shorter one is faster alone
WORKERS_PAY_S = 6.0
#: the real-time factor the estimate assumes (the loop runs 700-2500x real time on this machine's
#: missions; the estimate only has to tell seconds from minutes)
ESTIMATE_REALTIME_FACTOR = 1500.0


# ---------------------------------------------------------------------------------------- one run


@dataclass(frozen=True)
class RunOptions:
    """Options of every run of a campaign (the mission file gives the rest).

    Parameters
    ----------
    n_particles : int, optional
        Overrides the mission's ``filter.n_particles``.
    use_filter : bool
        False: dead reckoning instead of the particle filter.
    keep_timeseries : bool
        Return each run's time series, events and particle snapshots as well as its summary
        (heavier to ship back; off by default).
    """

    n_particles: int | None = None
    use_filter: bool = True
    keep_timeseries: bool = False

    def __post_init__(self):
        if self.n_particles is not None and self.n_particles < 1:
            raise ValueError(f"n_particles must be at least 1, got {self.n_particles}")


@dataclass(frozen=True)
class RunOutput:
    """What one run gives back: its seed, its summary and, with ``keep_timeseries``, the result."""

    seed: int
    summary: dict
    result: object = None  # SimulationResult without its routes (time series, events, particles)


_PLANS: dict[tuple[str, str], object] = {}
_PLANS_LOCK = threading.Lock()


def plan_from_text(mission_text: str, file: str = "<mission>"):
    """Load and plan a mission from its text; memoised per process (planning is deterministic)."""
    key = (hashlib.sha256(mission_text.encode("utf-8")).hexdigest(), file)
    with _PLANS_LOCK:
        plan = _PLANS.get(key)
    if plan is None:
        from pipebot.io.mission_file import load_mission_text, plan_loaded

        plan = plan_loaded(load_mission_text(mission_text, file))
        with _PLANS_LOCK:
            if len(_PLANS) > 8:
                _PLANS.clear()
            _PLANS[key] = plan
    return plan


def run_once(mission_text: str, seed: int, options: RunOptions = RunOptions(), *, map_table=None,
             file: str = "<mission>") -> RunOutput:
    """Simulate one run of a mission to its end: the unit of work of a campaign.

    Parameters
    ----------
    mission_text : str
        The mission file's text (what is run, byte for byte; its SHA-256 goes into the summary).
    seed : int
        Seed of every random stream of the run (:class:`~pipebot.core.loop.simulation.Simulation`).
    options : RunOptions
        Particles, filter or dead reckoning, whether to keep the time series.
    map_table : RangeTable, optional
        The map's range table; computed (through the on-disk cache) when not given. A campaign
        computes it once and passes it to every run.
    file : str
        Name of the mission file, for messages.

    Returns
    -------
    RunOutput
        ``summary`` is the run's summary (``pipebot simulate --json``); it depends only on the
        arguments (and the pipebot version), except its timing fields :data:`TIMING_FIELDS`.
    """
    from pipebot.io.run import advance, new_simulation

    plan = plan_from_text(mission_text, file)
    if map_table is None:
        from pipebot.io.cache import map_range_table

        map_table = map_range_table(plan)
    sim = new_simulation(plan, seed=int(seed), n_particles=options.n_particles, mission_text=mission_text,
                         use_filter=options.use_filter, map_table=map_table)
    t0 = time.perf_counter()
    advance(sim)  # (a signal stops it between steps; the run is then dropped)
    result = sim.result(wall_time_s=time.perf_counter() - t0)
    kept = None
    if options.keep_timeseries:
        import dataclasses

        kept = dataclasses.replace(result, truth_route=None, map_route=None)
    return RunOutput(int(seed), result.summary, kept)


def run_summary(mission_text: str, seed: int, options: RunOptions = RunOptions(), *, map_table=None,
                file: str = "<mission>") -> dict:
    """The summary dict of :func:`run_once` (mission text + seed + options -> summary)."""
    return run_once(mission_text, seed, options, map_table=map_table, file=file).summary


@dataclass(frozen=True)
class WorkerContext:
    """What every run of a campaign shares; shipped to each worker once.

    ``map_table`` is the plan's range table (:func:`pipebot.io.cache.map_range_table`), computed
    once in the parent; None lets each worker compute (or read from its cache) its own.
    """

    mission_text: str
    options: RunOptions = RunOptions()
    map_table: object = None
    file: str = "<mission>"

    def run(self, seed: int) -> RunOutput:
        return run_once(self.mission_text, seed, self.options, map_table=self.map_table, file=self.file)


def warm_up(context: WorkerContext) -> None:
    """Load the compiled kernels and plan the mission in this process (no run's result changes).

    The first simulation in a fresh process loads numba's compiled kernels from its cache
    (~0.3 s, ~20 s on a cold cache); doing it before the first run keeps it out of the runs'
    wall times. Everything random in a run comes from its own seed, so this leaves no trace.
    """
    from pipebot.io.run import advance, new_simulation

    plan = plan_from_text(context.mission_text, context.file)
    table = context.map_table
    if table is None:
        from pipebot.io.cache import map_range_table

        table = map_range_table(plan)
    sim = new_simulation(plan, seed=0, n_particles=context.options.n_particles,
                         use_filter=context.options.use_filter, map_table=table)
    advance(sim, WARM_UP_SIM_S)


def estimated_compute_s(context: WorkerContext, n_runs: int) -> float:
    """A rough estimate of a campaign's compute [s]: ``n_runs`` times the route's length over the
    cruise speed (the simulated time of a run, without its stops and turns) over
    :data:`ESTIMATE_REALTIME_FACTOR`."""
    plan = plan_from_text(context.mission_text, context.file)
    return n_runs * float(plan.estimated_duration_s) / ESTIMATE_REALTIME_FACTOR


def _run_task(context: WorkerContext, seed: int) -> RunOutput:
    """Module-level (picklable by reference) task for remote executors."""
    return context.run(seed)


# ------------------------------------------------------------------------------------ executors


class CampaignExecutor:
    """Where a campaign's runs go.

    Subclasses implement :meth:`start` (ship the :class:`WorkerContext`, get the workers ready),
    :meth:`submit` (one seed -> a :class:`concurrent.futures.Future` of a :class:`RunOutput`),
    :attr:`capacity` (how many runs to keep in flight) and :meth:`close`. Use as a context manager
    or call :meth:`close` yourself.
    """

    kind = "abstract"
    workers = 1

    def start(self, context: WorkerContext, n_runs: int | None = None) -> None:
        """Get ready for the campaign's ``n_runs`` runs (None: not known)."""
        raise NotImplementedError

    @property
    def capacity(self) -> int:
        return self.workers

    def submit(self, seed: int) -> cf.Future:
        raise NotImplementedError

    def close(self, *, cancel: bool = False) -> None:
        """Release the workers; ``cancel`` drops queued runs and stops running ones if it can."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(cancel=exc_type is not None)


class InlineExecutor(CampaignExecutor):
    """Runs every seed in this process, one after the other (``--jobs 1``)."""

    kind = "inline"
    workers = 1

    def __init__(self, *, warm: bool = True):
        self._context: WorkerContext | None = None
        self._warm = warm

    def start(self, context: WorkerContext, n_runs: int | None = None) -> None:
        self._context = context
        if self._warm:
            warm_up(context)

    def submit(self, seed: int) -> cf.Future:
        if self._context is None:
            raise RuntimeError("InlineExecutor.submit before start")
        fut: cf.Future = cf.Future()
        try:
            out = self._context.run(seed)
        except Exception as exc:  # a bug in a run: handed back like a remote one would be
            fut.set_exception(exc)
        else:
            fut.set_result(out)
        return fut


_WORKER_CONTEXT: WorkerContext | None = None
#: signals a worker leaves to the parent, which stops the workers itself (SIGKILL)
_PARENT_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _init_worker(context: WorkerContext, barrier, warm: bool) -> None:
    """Process-pool initializer: keep the context, warm up, wait until every worker is warm."""
    global _WORKER_CONTEXT
    for s in _PARENT_SIGNALS:  # Ctrl-C and SIGTERM (to the process group) are the parent's to handle
        signal.signal(s, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # blocked by the parent while it spawned this process
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(_PARENT_SIGNALS))
    _WORKER_CONTEXT = context
    if warm:
        warm_up(context)
    if barrier is not None:
        try:
            barrier.wait(timeout=WARM_UP_TIMEOUT_S)
        except threading.BrokenBarrierError:
            pass


def _worker_pid() -> int:
    return os.getpid()


def _run_in_worker(seed: int) -> RunOutput:
    if _WORKER_CONTEXT is None:  # pragma: no cover - the initializer always ran
        raise RuntimeError("campaign worker without a context")
    return _WORKER_CONTEXT.run(seed)


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


class ProcessExecutor(CampaignExecutor):
    """``jobs`` local compute slots: worker processes (:class:`concurrent.futures.ProcessPoolExecutor`)
    and, by default (``parent_runs``), this process as one of them.

    Workers are started with the ``spawn`` method (``forkserver`` is also accepted): forking a
    parent that runs threads (numba's, the progress bar's) can deadlock. Each worker gets the
    context once, through the pool's initializer, warms up (:func:`warm_up`) and ignores SIGINT
    and SIGTERM: the parent handles them and stops the workers (SIGKILL: nothing of a dropped
    run is kept).

    With ``parent_runs`` (the CLI's ``--jobs J``) the pool has ``J - 1`` processes and this process
    runs the rest, on a compute thread: it warms up while the workers start (in parallel, on other
    cores), and a run goes to whichever slot is free first, so the workers' start-up (a few
    seconds: the interpreter, the imports, the kernels from numba's cache) is never waited for.
    A campaign whose estimated compute (:func:`estimated_compute_s`) is under ``workers_pay_s``
    starts no worker: it runs as ``--jobs 1`` does (an :class:`InlineExecutor`). A run is the same
    wherever it runs (its seed decides everything).
    """

    kind = "processes"

    def __init__(self, jobs: int, *, start_method: str = "spawn", warm: bool = True,
                 parent_runs: bool = True, workers_pay_s: float = WORKERS_PAY_S):
        if jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {jobs}")
        if start_method not in ("spawn", "forkserver"):
            raise ValueError(f"start_method must be 'spawn' or 'forkserver', got {start_method!r}")
        self.workers = int(jobs)
        self._method = start_method
        self._warm = warm
        self._parent_runs = bool(parent_runs)
        self._n_procs = self.workers - 1 if self._parent_runs else self.workers
        self._workers_pay_s = float(workers_pay_s)
        self._inline: InlineExecutor | None = None  # every run here (no worker would pay)
        #: worker processes started (none for a campaign too short to pay for them)
        self.workers_started = 0
        self._pool: cf.ProcessPoolExecutor | None = None
        self._context: WorkerContext | None = None
        self._lock = threading.Lock()
        self._queue: list[tuple[int, cf.Future]] = []
        self._idle_procs = 0
        self._parent_idle = False
        self._wake = threading.Condition(self._lock)
        self._thread: threading.Thread | None = None
        self._closed = False
        #: seconds from start() until each worker process was warm (None while it was not)
        self.worker_ready_s: list[float] = []

    def start(self, context: WorkerContext, n_runs: int | None = None) -> None:
        t0 = time.perf_counter()
        if (self._parent_runs and n_runs is not None
                and (n_runs <= 1 or estimated_compute_s(context, n_runs) < self._workers_pay_s)):
            # too short for a worker to pay for its start-up: this process runs them, as --jobs 1
            self._inline = InlineExecutor(warm=self._warm)
            self._inline.start(context, n_runs)
            return
        ready = self._start_pool(context) if self._n_procs else []
        self.workers_started = len(ready)
        if not self._parent_runs:
            for f in ready:
                f.result()
            self.worker_ready_s = [round(time.perf_counter() - t0, 3)] * len(ready)
            return
        for f in ready:
            f.add_done_callback(lambda f, t0=t0: self._proc_ready(f, t0))
        self._context = context
        if self._warm:
            warm_up(context)
        self._thread = threading.Thread(target=self._parent_loop, name="pipebot-campaign-run", daemon=True)
        with self._lock:
            self._parent_idle = True
        self._thread.start()

    def _start_pool(self, context: WorkerContext) -> list[cf.Future]:
        ctx = multiprocessing.get_context(self._method)
        n = self._n_procs
        barrier = ctx.Barrier(n) if n > 1 else None
        self._pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker,
                                            initargs=(context, barrier, self._warm))
        # The pool starts a process per submission while none is idle: one task per worker
        # starts them all; the barrier holds each until all are warm. SIGINT is blocked while
        # they are spawned (the mask is inherited), so a Ctrl-C or a SIGTERM to the process group
        # reaches only this process (once unblocked), never a worker before its initializer
        # ignores it.
        masked = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(_PARENT_SIGNALS)) if masked else None
        # One compute thread per worker: J workers with a multi-threaded BLAS or numba each
        # would oversubscribe the cores (the spawned children read these at import).
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        os.environ.update(dict.fromkeys(_THREAD_VARS, "1"))
        try:
            return [self._pool.submit(_worker_pid) for _ in range(n)]
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            if masked:
                signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)

    def _proc_ready(self, f: cf.Future, t0: float) -> None:
        if f.cancelled() or f.exception() is not None:
            return  # a worker that did not start takes no runs (the others and this process do)
        with self._lock:
            self.worker_ready_s.append(round(time.perf_counter() - t0, 3))
            self._idle_procs += 1
            self._dispatch()

    def _dispatch(self) -> None:
        """Hand queued runs to free slots (the lock held): idle worker processes, this process."""
        while self._queue and self._idle_procs > 0 and not self._closed:
            seed, outer = self._queue.pop(0)
            if not outer.set_running_or_notify_cancel():
                continue  # cancelled while queued
            self._idle_procs -= 1
            inner = self._pool.submit(_run_in_worker, seed)
            inner.add_done_callback(lambda f, outer=outer: self._proc_done(f, outer))
        if self._queue and self._parent_idle:
            self._wake.notify()

    def _proc_done(self, f: cf.Future, outer: cf.Future) -> None:
        if f.cancelled():
            outer.cancel()
        elif f.exception() is not None:
            outer.set_exception(f.exception())
        else:
            outer.set_result(f.result())
        with self._lock:
            self._idle_procs += 1
            self._dispatch()

    def _parent_loop(self) -> None:
        while True:
            with self._lock:
                while not self._closed and not self._queue:
                    self._wake.wait()
                if self._closed:
                    return
                seed, outer = self._queue.pop(0)
                if not outer.set_running_or_notify_cancel():
                    continue  # cancelled while queued
                self._parent_idle = False
            try:
                out = self._context.run(seed)
            except BaseException as exc:  # a bug in a run: handed back like a worker's would be
                outer.set_exception(exc)
            else:
                outer.set_result(out)
            with self._lock:
                self._parent_idle = True
                self._dispatch()

    def submit(self, seed: int) -> cf.Future:
        if self._inline is not None:
            return self._inline.submit(seed)
        if not self._parent_runs:
            if self._pool is None:
                raise RuntimeError("ProcessExecutor.submit before start")
            return self._pool.submit(_run_in_worker, int(seed))
        if self._thread is None:
            raise RuntimeError("ProcessExecutor.submit before start")
        fut: cf.Future = cf.Future()
        with self._lock:
            self._queue.append((int(seed), fut))
            self._dispatch()
        return fut

    def close(self, *, cancel: bool = False) -> None:
        with self._lock:
            if cancel:
                for _, fut in self._queue:
                    fut.cancel()
                self._queue.clear()
            self._closed = True
            self._wake.notify_all()
        thread, self._thread = self._thread, None
        if thread is not None and not cancel:
            thread.join()  # its current run; on cancel it is dropped (a daemon thread)
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if not cancel and len(self.worker_ready_s) == self._n_procs:
            pool.shutdown(wait=True)
            return
        # a worker still starting when every run is done has none to lose: it is not waited for
        # (a short campaign would otherwise wait for its start-up). The workers ignore SIGTERM
        # (it is the parent's to handle): stop them with SIGKILL, and reap them
        procs = list((getattr(pool, "_processes", None) or {}).values())
        if hasattr(pool, "kill_workers"):  # Python >= 3.14
            pool.kill_workers()
        else:  # before 3.14 the pool has no public way to stop running tasks: its processes (ours)
            pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:  # the runs in flight are dropped: stop their processes now
                if p.is_alive():
                    p.kill()
        for p in procs:
            p.join(timeout=5.0)


class DaskExecutor(CampaignExecutor):
    """A Dask distributed scheduler (``--scheduler ADDRESS``; needs ``pip install 'pipebot[dask]'``).

    The context is scattered to every worker once (``broadcast=True``); each run is a task
    ``_run_task(context, seed)`` (``pure=False``). The workers need pipebot installed (the same
    version: it is in every summary). The runs in flight are as many as the cluster has threads.

    Parameters
    ----------
    address : str or object
        The scheduler's address (``tcp://host:8786``) or anything ``distributed.Client`` accepts
        (a ``LocalCluster``).
    client : distributed.Client, optional
        Use this client instead of connecting (it is then not closed by :meth:`close`).
    timeout_s : float
        How long to wait for the scheduler.
    """

    kind = "dask"

    def __init__(self, address=None, *, client=None, timeout_s: float = 10.0):
        if address is None and client is None:
            raise ValueError("DaskExecutor needs a scheduler address or a client")
        self._address = address
        self._client = client
        self._own_client = client is None
        self._timeout_s = float(timeout_s)
        self._executor = None
        self._context_future = None

    def connect(self) -> None:
        """Connect to the scheduler (done by :meth:`start` if not before); PipebotError if unreachable."""
        if self._client is not None:
            return
        distributed = import_distributed()
        try:
            self._client = distributed.Client(self._address, timeout=self._timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            raise PipebotError(f"cannot reach the Dask scheduler at {self._address}: {exc}") from None

    def start(self, context: WorkerContext, n_runs: int | None = None) -> None:
        self.connect()
        self._context_future = self._client.scatter(context, broadcast=True, hash=False)
        self._executor = self._client.get_executor(pure=False)

    @property
    def workers(self) -> int:
        if self._client is None:
            return 1
        return max(1, sum(self._client.nthreads().values()))

    def submit(self, seed: int) -> cf.Future:
        if self._executor is None:
            raise RuntimeError("DaskExecutor.submit before start")
        return self._executor.submit(_run_task, self._context_future, int(seed))

    def close(self, *, cancel: bool = False) -> None:
        ex, self._executor = self._executor, None
        if ex is not None:
            ex.shutdown(wait=not cancel)
        if self._context_future is not None:
            self._context_future.release()
            self._context_future = None
        if self._client is not None and self._own_client:
            self._client.close()
            self._client = None


def import_distributed():
    """``import distributed``, or a PipebotError (exit code 2) saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise PipebotError("--scheduler needs Dask's distributed scheduler: "
                           "pip install 'pipebot[dask]' (or: pip install distributed)") from None
    return distributed


def make_executor(*, jobs: int = 1, scheduler: str | None = None) -> CampaignExecutor:
    """The executor for ``--jobs J [--scheduler ADDRESS]``: Dask, processes (J > 1) or inline.

    With a scheduler it connects at once, so a missing extra or an unreachable scheduler is a
    PipebotError (exit code 2) before anything is written.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    if scheduler is not None:
        executor = DaskExecutor(scheduler)
        executor.connect()
        return executor
    if jobs > 1:
        return ProcessExecutor(jobs)
    return InlineExecutor()


# ------------------------------------------------------------------------------------- campaign


@dataclass(frozen=True)
class CampaignResult:
    """The runs of a campaign that finished (sorted by seed) and how it went (times in s)."""

    outputs: tuple[RunOutput, ...]
    seeds: tuple[int, ...]
    interrupted: bool
    executor: str
    workers: int
    startup_s: float  # starting and warming the workers
    wall_time_s: float  # from the first submission to the last result (or the interrupt)
    shutdown_s: float = 0.0  # closing the executor

    @property
    def summaries(self) -> list[dict]:
        return [o.summary for o in self.outputs]


def campaign_seeds(first_seed: int, n_runs: int) -> tuple[int, ...]:
    """``first_seed, first_seed + 1, ..., first_seed + n_runs - 1``."""
    if first_seed < 0:
        raise ValueError(f"first_seed must be >= 0, got {first_seed}")
    if n_runs < 1:
        raise ValueError(f"n_runs must be at least 1, got {n_runs}")
    return tuple(range(int(first_seed), int(first_seed) + int(n_runs)))


def run_campaign(context: WorkerContext, seeds: Iterable[int], executor: CampaignExecutor, *,
                 on_result: Callable[[RunOutput], None] | None = None,
                 on_started: Callable[[], None] | None = None,
                 guard: InterruptGuard | None = None) -> CampaignResult:
    """Run every seed on the executor; hand each finished run to ``on_result`` as it finishes.

    At most ``executor.capacity + 1`` runs are in flight, so a Ctrl-C (KeyboardInterrupt) stops
    submitting at once: the queued and running runs are dropped, the executor closed, and the runs
    that finished come back with ``interrupted=True``. An exception raised by a run (a bug) or by
    ``on_result`` closes the executor and propagates.

    Parameters
    ----------
    context : WorkerContext
        Mission text, options and range table shared by the runs.
    seeds : iterable of int
        The runs' seeds (each run is independent of the others and of the executor).
    executor : CampaignExecutor
        Not yet started; started here (``startup_s``) and closed before returning.
    on_result : callable, optional
        Called in this thread with each :class:`RunOutput`, in the order the runs finish.
    on_started : callable, optional
        Called once the workers are ready.
    guard : InterruptGuard, optional
        Holds a signal while a finished run is recorded and handed to ``on_result`` (so a run
        is either in the result and written, or dropped); see :mod:`pipebot.io.interrupts`.
    """
    seeds = tuple(int(s) for s in seeds)
    if len(set(seeds)) != len(seeds):
        raise ValueError("seeds must be distinct")
    outputs: list[RunOutput] = []
    interrupted = False

    def record(out: RunOutput) -> None:
        with guard.held() if guard is not None else contextlib.nullcontext():
            outputs.append(out)
            if on_result is not None:
                on_result(out)

    t0 = time.perf_counter()
    t_started = None
    ok = False
    try:
        executor.start(context, len(seeds))
        t_started = time.perf_counter()
        if on_started is not None:
            on_started()
        todo = iter(seeds)
        pending: set[cf.Future] = set()
        exhausted = False
        while True:
            while not exhausted and len(pending) < executor.capacity + 1:
                seed = next(todo, None)
                if seed is None:
                    exhausted = True
                    break
                fut = executor.submit(seed)
                if fut.done() and fut.exception() is None:  # inline: finished already
                    record(fut.result())
                else:
                    pending.add(fut)
            if not pending:
                if exhausted:
                    break
                continue
            done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                record(fut.result())
        ok = True
    except KeyboardInterrupt:
        interrupted = True
    finally:
        t_end = time.perf_counter()
        if t_started is None:  # stopped while starting
            t_started = t_end
        workers = executor.workers
        try:
            executor.close(cancel=not ok)
        except KeyboardInterrupt:  # while closing: stop the workers instead of waiting for them
            interrupted = True
            executor.close(cancel=True)
    outputs.sort(key=lambda o: o.seed)
    return CampaignResult(tuple(outputs), seeds, interrupted, executor.kind, workers,
                          startup_s=t_started - t0, wall_time_s=t_end - t_started,
                          shutdown_s=time.perf_counter() - t_end)


# ------------------------------------------------------------------------------------ aggregate


def wilson_interval(successes: int, n: int, *, z: float = Z_95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion (None when ``n`` is 0).

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = successes / n``
    (E. B. Wilson, 1927). Unlike the normal ("Wald") interval it stays inside [0, 1] and does
    not collapse to a point at 0 or n successes.
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n] with n >= 0, got {successes} of {n}")
    if n == 0:
        return None
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exactly 0 and 1 at the ends
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def percentile_summary(values: Iterable[float | None], digits: int = 6) -> dict:
    """``{n, p50, p90, p99, max}`` of the values that are not None (numpy's linear percentiles).

    With no values every statistic is None (and ``n`` is 0).
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    out: dict = {"n": int(x.size)}
    if x.size and not np.all(np.isfinite(x)):
        raise ValueError("percentile_summary got non-finite values")
    qs = np.percentile(x, PERCENTILES) if x.size else [None] * len(PERCENTILES)
    for q, v in zip(PERCENTILES, qs, strict=True):
        out[f"p{q}"] = None if v is None else round(float(v), digits)
    out["max"] = round(float(x.max()), digits) if x.size else None
    return out


def aggregate(summaries: Sequence[Mapping], *, seeds: Sequence[int] | None = None,
              interrupted: bool = False, campaign: Mapping | None = None) -> dict:
    """The aggregate of a campaign's run summaries (``aggregate.json``; docs/campaigns.md).

    Parameters
    ----------
    summaries : sequence of dict
        The summaries of the runs that finished (any order).
    seeds : sequence of int, optional
        The seeds asked for (default: those of the summaries); the missing ones are listed.
    interrupted : bool
        The campaign was stopped before every seed ran.
    campaign : mapping, optional
        How it was run (executor, workers, wall time): copied under ``campaign``. Everything
        else in the aggregate depends only on the summaries.
    """
    runs = sorted(summaries, key=lambda s: s["seed"])
    done = [int(s["seed"]) for s in runs]
    asked = sorted(int(s) for s in seeds) if seeds is not None else done
    n = len(runs)
    k = sum(1 for s in runs if s["success"])
    ci = wilson_interval(k, n)
    failures = Counter(s["failure"] or "unknown" for s in runs if not s["success"])
    ok = [s for s in runs if s["success"]]
    first = runs[0] if runs else {}
    done_set = set(done)
    return {
        "mission": first.get("mission"),
        "mission_sha256": first.get("mission_sha256"),
        "pipebot_version": first.get("pipebot_version"),
        "localization": first.get("localization"),
        "n_particles": first.get("n_particles"),
        "runs_requested": len(asked),
        "runs_completed": n,
        "interrupted": bool(interrupted),
        "first_seed": asked[0] if asked else None,
        "last_seed": asked[-1] if asked else None,
        "seeds_missing": [s for s in asked if s not in done_set],
        "success": {
            "count": k,
            "rate": round(k / n, 6) if n else None,
            "ci95_low": round(ci[0], 6) if ci else None,
            "ci95_high": round(ci[1], 6) if ci else None,
            "method": "wilson",
        },
        "failures": dict(sorted(failures.items(), key=lambda kv: (-kv[1], kv[0]))),
        "wrong_turns_total": sum(int(s.get("wrong_turns") or 0) for s in runs),
        # the worst outcome against the safe one: runs with a turn begun more than 0.25 m from its
        # fitting (a wrong turn), and runs that stopped on a map mismatch
        "runs_with_wrong_turns": sum(1 for s in runs if int(s.get("wrong_turns") or 0) > 0),
        "safe_stops": sum(1 for s in runs if s.get("failure") in SAFE_STOPS),
        "metrics": {
            "localization_rmse_m": percentile_summary(s["localization_rmse_m"] for s in runs),
            "localization_max_error_m": percentile_summary(s["localization_max_error_m"] for s in runs),
            "abs_switch_error_m": percentile_summary(
                abs(e) for s in runs for e in (s.get("switch_errors_m") or []) if e is not None),
            "sim_time_s": percentile_summary(s["sim_time_s"] for s in runs),
            "energy_wh": percentile_summary(s["energy_wh"] for s in runs),
            "mission_time_s": percentile_summary(s["sim_time_s"] for s in ok),
            "mission_energy_wh": percentile_summary(s["energy_wh"] for s in ok),
            "final_distance_to_end_m": percentile_summary(s.get("final_distance_to_end_m") for s in ok),
        },
        "campaign": dict(campaign or {}),
    }


def without_timing(summary: Mapping) -> dict:
    """A summary without the fields that measure the machine (:data:`TIMING_FIELDS`)."""
    return {k: v for k, v in summary.items() if k not in TIMING_FIELDS}


def run_dir_name(seed: int) -> str:
    """Folder of one run of a campaign under ``OUT/runs/``: ``seed-000123``."""
    return f"seed-{int(seed):06d}"

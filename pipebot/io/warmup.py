"""The first run of a new build: its kernels compiled on two cores instead of one.

numba compiles a kernel the first time it is called, and a cold first ``pipebot simulate`` spends
almost all of its time there (lab mission, this project's 2-core machine: 65 s of which 58 s
compiling; then ~2 s with the kernels cached). Two calls hold most of it, one after the other in a
run: the range table's ray casting (``sensing.casting.beam_min_kernel``, ~20 s) and the plant's tick
loop (``loop.ticks.run_readings``, ~33 s; the filter's kernels ~5 s).

:func:`start` compiles the tick loop in a second process, which writes it to the shared on-disk
cache (:func:`pipebot.core._jit.cache_dir`), while this process casts the range table (compiling the
casting); :meth:`Warmup.wait` then waits for it, and the simulation loads the tick loop from the
cache. The second process builds the world side of a 3 m straight pipe with a flat range table: the
same kernels with the same argument types as any mission's, and no casting. Nothing of it reaches a
run: a kernel is compiled from the same source either way (the cache is keyed by the core's
sources), and if the second process fails or cannot start, this one compiles what is missing.

    python -m pipebot.io.warmup     # what the second process runs

``PIPEBOT_WARMUP=0`` in the environment starts no second process (one core compiles everything, as
before; ``benchmarks/bench_first_run.py`` compares the two).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

__all__ = ["Warmup", "start"]

#: the second process's mission: a straight pipe, no map error (no truth table to cast)
WARMUP_MISSION = """schema_version: 1
name: warmup
route:
  - {type: straight, length_m: 3.0, diameter_m: 0.3}
  - {type: end, kind: cap}
scenario: {map_length_error_frac: 0.0}
"""
#: seconds to wait for the second process at most (it compiles for ~30 s on a free core)
WAIT_S = 300.0


class Warmup:
    """A second process compiling the tick loop (see the module docstring); ``None``-like when the
    kernels were cached already or it could not start."""

    def __init__(self, proc: subprocess.Popen | None):
        self._proc = proc

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def kill(self) -> None:
        """Stop the second process now (this process failed or was interrupted)."""
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()

    def wait(self) -> int | None:
        """Wait for the second process (at most :data:`WAIT_S`; then it is stopped and this process
        compiles what is missing itself). Returns its exit status (None: there was none)."""
        proc, self._proc = self._proc, None
        if proc is None:
            return None
        try:
            return proc.wait(timeout=WAIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
        except BaseException:  # Ctrl-C while waiting: do not leave it compiling
            proc.kill()
            proc.wait()
            raise


def start() -> Warmup:
    """Start compiling the tick loop in a second process if this build's kernels are not cached
    (and this machine has a second core, and ``PIPEBOT_WARMUP`` is not ``0``); returns a :class:`Warmup` to :meth:`~Warmup.wait` on."""
    from pipebot.core._jit import kernels_cached

    if kernels_cached() or (os.cpu_count() or 1) < 2 or os.environ.get("PIPEBOT_WARMUP", "1") == "0":
        return Warmup(None)
    import pipebot

    try:  # run from the folder this pipebot is imported from (not a checkout the cwd may hold)
        proc = subprocess.Popen([sys.executable, "-m", "pipebot.io.warmup"], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                cwd=Path(pipebot.__file__).resolve().parents[1])
    except OSError:
        return Warmup(None)
    return Warmup(proc)


def compile_tick_loop() -> None:
    """Build the world side of :data:`WARMUP_MISSION` (its constructor compiles the tick loop)."""
    import numpy as np

    from pipebot.core.loop.world_side import WorldSide
    from pipebot.core.sensing.range_table import RangeTable
    from pipebot.io.mission_file import load_mission_text, plan_loaded

    plan = plan_loaded(load_mission_text(WARMUP_MISSION, "warmup.yaml"))
    sensors = plan.mission.sensors.ultrasonic
    max_m = np.array([u.max_range_m for u in sensors], dtype=float)
    length = plan.route.length_m
    table = RangeTable(np.array([0.0, length]), np.repeat(max_m[:, None], 2, axis=1), max_m,
                       tuple(f"ranger{i}" for i in range(len(sensors))))
    rngs = {k: np.random.default_rng(i) for i, k in enumerate(
        ("rng_world", "rng_plant", "rng_ranger", "rng_faults", "rng_imu", "rng_disturbances"))}
    WorldSide(plan, table, **rngs)


if __name__ == "__main__":  # pragma: no cover - run as the second process
    compile_tick_loop()

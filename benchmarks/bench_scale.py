"""The longest route: ky4's ~14.6 km of >= 9-in mains, simulated as a user would (issue 16, "Scale").

1. ``pipebot import-network ky4 --from O-Pump-2 --to T-3`` (the two ends of ky4's longest path of
   >= 9-in mains: 14.6 km, 118 configurations; the nodes bench_tables.py uses) into a temporary
   folder.
2. ``pipebot simulate ROUTE.yaml --seed S --out DIR --json`` as a subprocess with an empty
   range-table cache (``PIPEBOT_CACHE_DIR`` pointed at a fresh folder whose ``numba`` entry links
   to the machine's compiled kernels: the kernels are not what this measures, the first-run
   benchmark is), timed from its start to its exit; its peak resident set from the kernel
   (``ru_maxrss`` of the child, Linux: kB).

3. With ``--dask-seeds N`` (N >= 2): a campaign of N seeds of the same route on Dask, on a local
   cluster of two worker processes (one thread each) that the benchmark starts itself:
   ``pipebot simulate ROUTE.yaml --runs N --seed S --scheduler ADDRESS --out DIR --json``, timed
   as a whole; its aggregate's outcomes are reported (``dask`` in the JSON).

Prints JSON: the wall time, the peak RSS, the run's outcome (whatever the battery model says
about a ~40 h mission is the outcome: ``battery_empty`` is reported, not hidden), its simulated
time and loop time, and the goals (<= 60 s, <= 1 GB) checked.

    python benchmarks/bench_scale.py [--seed 0] [--keep DIR] [--dask-seeds 20]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
START, GOAL = "O-Pump-2", "T-3"


def _numba_cache() -> Path:
    base = Path(os.environ.get("PIPEBOT_CACHE_DIR") or Path.home() / ".cache" / "pipebot")
    return base / "numba"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, default=None, help="copy the run folder here")
    ap.add_argument("--dask-seeds", type=int, default=0, metavar="N",
                    help="also run a campaign of N seeds on a local Dask cluster of two workers")
    args = ap.parse_args()
    if args.dask_seeds == 1 or args.dask_seeds < 0:
        raise SystemExit("bench_scale: --dask-seeds must be 0 or >= 2")
    try:
        import wntr  # noqa: F401
    except ImportError:
        raise SystemExit("bench_scale needs wntr: pip install -e '.[networks]'") from None
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp:
        tmp = Path(tmp)
        route = tmp / "ky4-long.yaml"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pipebot", "import-network", "ky4", "--from", START, "--to", GOAL,
                        "-o", str(route)], check=True, capture_output=True, cwd=ROOT)
        import_s = time.perf_counter() - t0
        cache = tmp / "cache"
        cache.mkdir()
        if _numba_cache().is_dir():
            (cache / "numba").symlink_to(_numba_cache(), target_is_directory=True)
        env = dict(os.environ, PIPEBOT_CACHE_DIR=str(cache))
        out = tmp / "run"
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pipebot", "simulate", str(route), "--seed", str(args.seed),
                               "--out", str(out), "--json"], capture_output=True, text=True, env=env, cwd=ROOT)
        wall = time.perf_counter() - t0
        peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        if proc.returncode not in (0, 1):
            raise SystemExit(f"simulate exited {proc.returncode}:\n{proc.stderr[-3000:]}")
        summary = json.loads(proc.stdout)
        if args.keep is not None:
            shutil.copytree(out, args.keep, dirs_exist_ok=True)
        dask = _dask_campaign(route, tmp / "campaign", args, env) if args.dask_seeds else None
    rss_gb = peak_kb / 1024**2
    print(json.dumps({
        "route": f"ky4 {START} -> {GOAL}", "import_s": round(import_s, 1),
        "route_length_m": summary.get("route_length_m"), "configurations": summary.get("configurations_total"),
        "whole_command_s": round(wall, 1), "peak_rss_gb": round(rss_gb, 3),
        "peak_rss_note": ("import-network's peak: simulate's was not larger" if peak_kb == before else None),
        "success": summary.get("success"), "failure": summary.get("failure"),
        "failure_detail": summary.get("failure_detail"), "sim_time_s": summary.get("sim_time_s"),
        "loop_wall_time_s": summary.get("wall_time_s"), "realtime_factor": summary.get("realtime_factor"),
        "configurations_passed": summary.get("configurations_passed"),
        "goals": {"whole_command_le_60_s": wall <= 60.0, "peak_rss_le_1_gb": rss_gb <= 1.0},
        "dask": dask,
    }, indent=2))


def _dask_campaign(route: Path, out: Path, args, env: dict) -> dict:
    """``--runs N --scheduler`` on a local cluster of two single-threaded worker processes."""
    try:
        import distributed
    except ImportError:
        raise SystemExit("bench_scale --dask-seeds needs dask: pip install -e '.[dask]'") from None
    t0 = time.perf_counter()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        start_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pipebot", "simulate", str(route), "--runs",
                               str(args.dask_seeds), "--seed", str(args.seed), "--scheduler",
                               cluster.scheduler_address, "--out", str(out), "--json"],
                              capture_output=True, text=True, env=env, cwd=ROOT)
        wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"the Dask campaign exited {proc.returncode}:\n{proc.stderr[-3000:]}")
    agg = json.loads(proc.stdout)
    return {"workers": 2, "cluster_start_s": round(start_s, 1), "whole_command_s": round(wall, 1),
            "runs_requested": agg.get("runs_requested"), "runs_completed": agg.get("runs_completed"),
            "success": agg.get("success"), "failures": agg.get("failures"),
            "runs_with_wrong_turns": agg.get("runs_with_wrong_turns"), "safe_stops": agg.get("safe_stops"),
            "campaign": agg.get("campaign")}


if __name__ == "__main__":
    main()

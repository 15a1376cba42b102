"""The longest route: ky4's ~14.6 km of >= 9-in mains, simulated as a user would (issue 16, "Scale").

1. ``pipebot import-network ky4 --from O-Pump-2 --to T-3`` (the two ends of ky4's longest path of
   >= 9-in mains: 14.6 km, 118 configurations; the nodes bench_tables.py uses) into a temporary
   folder.
2. ``pipebot simulate ROUTE.yaml --seed S --out DIR --json`` as a subprocess with an empty
   range-table cache (``PIPEBOT_CACHE_DIR`` pointed at a fresh folder whose ``numba`` entry links
   to the machine's compiled kernels: the kernels are not what this measures, the first-run
   benchmark is), timed from its start to its exit; its peak resident set from the kernel
   (``ru_maxrss`` of the child, Linux: kB).

Prints JSON: the wall time, the peak RSS, the run's outcome (whatever the battery model says
about a ~40 h mission is the outcome: ``battery_empty`` is reported, not hidden), its simulated
time and loop time, and the goals (<= 60 s, <= 1 GB) checked.

    python benchmarks/bench_scale.py [--seed 0] [--keep DIR]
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
    args = ap.parse_args()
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
    }, indent=2))


if __name__ == "__main__":
    main()

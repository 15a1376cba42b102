"""The first run of a new build: ``pipebot simulate`` on the lab mission with an empty kernel cache.

Each round makes a fresh cache folder (``PIPEBOT_CACHE_DIR``: numba's kernels and the range tables),
times the command cold with the tick loop compiled in a second process (pipebot.io.warmup, the
default) and cold with one process (``PIPEBOT_WARMUP=0``), in turn, then warm (the same folder
again). Times are the whole command's wall time, from process start to exit (what a user waits
for after ``pip install``: README command 1 runs this mission). Prints JSON::

    {"mission", "rounds", "cold_warmup_s", "cold_one_process_s", "warm_s", "cold_ratio",
     "cpu_count", "load_before"}

``cold_ratio`` is the median of cold with the second process over cold without it.

    python benchmarks/bench_first_run.py [--mission PATH] [--rounds R]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

ROOT = Path(__file__).resolve().parents[1]


def _timed(mission: str, cache: Path, warmup: bool) -> float:
    env = dict(os.environ, PIPEBOT_CACHE_DIR=str(cache), PIPEBOT_WARMUP="1" if warmup else "0")
    env.pop("NUMBA_CACHE_DIR", None)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pipebot", "simulate", mission, "--no-output", "--json"],
                          env=env, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or not json.loads(proc.stdout).get("success"):
        raise SystemExit(f"bench_first_run: the run failed:\n{proc.stderr[-2000:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "lab-14in-pipe.yaml"))
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    load = os.getloadavg()[0]
    with_w, without, warm = [], [], []
    with tempfile.TemporaryDirectory(prefix="pipebot-first-run-") as tmp:
        for r in range(max(args.rounds, 1)):
            for mode in (True, False) if r % 2 == 0 else (False, True):
                cache = Path(tmp) / f"cache-{r}-{int(mode)}"
                (with_w if mode else without).append(_timed(args.mission, cache, mode))
                print(f"bench_first_run: round {r + 1}, {'two processes' if mode else 'one process'}: "
                      f"{(with_w if mode else without)[-1]:.1f} s", file=sys.stderr)
            warm.append(_timed(args.mission, cache, True))
    print(json.dumps({
        "mission": Path(args.mission).stem,
        "rounds": len(with_w),
        "cold_warmup_s": [round(x, 2) for x in with_w],
        "cold_one_process_s": [round(x, 2) for x in without],
        "warm_s": [round(x, 2) for x in warm],
        "cold_ratio": round(median(with_w) / median(without), 3),
        "cpu_count": os.cpu_count(),
        "load_before": round(load, 2),
    }, indent=1))


if __name__ == "__main__":
    main()

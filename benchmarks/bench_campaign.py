"""Monte Carlo campaign: ``--jobs 2`` (two worker processes) against ``--jobs 1`` (this process).

The same campaign (a shipped mission, seeds ``first_seed .. first_seed + runs - 1``) is run by
:func:`pipebot.io.campaign.run_campaign` twice: with :class:`~pipebot.io.campaign.InlineExecutor`
(what ``pipebot simulate --runs M --jobs 1`` uses) and with
:class:`~pipebot.io.campaign.ProcessExecutor` of ``jobs`` workers (``--jobs J``). Each executor is
started and warmed first (every worker imports pipebot's dependencies, plans the mission and
loads numba's compiled kernels: 2-3 s for a fresh process here, ~20 s more on a cold numba
cache): ``startup_s`` reports it, and ``wall_s`` is the time from the first submission to the last result, which is what grows
with the number of runs. ``total_s`` adds the two and the executor's shutdown.

The per-run summaries of both campaigns are compared field by field (all but ``wall_time_s`` and
``realtime_factor``): ``identical`` must be true. Prints JSON; the goal on a 2-core machine is
``ratio_best_wall`` (the best jobs-J wall over the best jobs-1 wall, of ``--repeat`` alternated
rounds) <= 0.6. Each round reports ``loadavg_1min`` and ``parallel_headroom`` (the speed-up J
busy-looping processes got just before it: J on an idle machine), which say how much of the
machine was free: the 2 cores may be shared with other work.
``sum_run_wall_s`` adds the runs' own ``wall_time_s``: when it grows with J, the runs were
slowed down by each other or by other work, not by the campaign's overhead.

``whole_command`` is what a user waits for: ``pipebot simulate MISSION --runs M --jobs J --out DIR
--json`` as a subprocess, from its start to its exit (the interpreter, the imports, the plan, the
range table from its cache, the workers' start-up, the runs, writing every run folder and the
aggregate), for J = 1 and J = ``--jobs``, alternated over ``--repeat`` rounds; the runs' summaries
of the two commands (read back from their folders, timing fields aside) must be identical. Its
``ratio_best`` is the best J command over the best jobs-1 command (the issue's goals: <= 0.55 on
``network-district`` with 24 runs, <= 1.0 for 6 runs of ``bend-90``). ``--no-in-process`` times
the commands only.

Run: ``python benchmarks/bench_campaign.py [--mission missions/bend-90.yaml] [--runs 20] [--jobs 2]
[--repeat 3]``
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

from pipebot.io import campaign as cp
from pipebot.io.cache import map_range_table
from pipebot.io.mission_file import load_mission, plan_loaded

ROOT = Path(__file__).resolve().parents[1]


def _busy(n: int) -> float:
    t0 = time.perf_counter()
    acc = 0
    for i in range(n):
        acc += i * i
    return time.perf_counter() - t0


def parallel_headroom(jobs: int, n: int = 3_000_000) -> float:
    """Speed-up the machine gives right now to ``jobs`` CPU-bound processes (ideal: ``jobs``).

    The 2 cores may be shared with other work: this says how much of them was free, to read
    ``ratio_wall`` against.
    """
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(jobs) as pool:
        pool.map(_busy, [1000] * jobs)  # processes up
        t1 = min(pool.map(_busy, [n]))
        t0 = time.perf_counter()
        pool.map(_busy, [n] * jobs, chunksize=1)
        tj = time.perf_counter() - t0
    return jobs * t1 / tj


def timed(context, seeds, executor) -> tuple[cp.CampaignResult, float]:
    t0 = time.perf_counter()
    result = cp.run_campaign(context, seeds, executor)
    return result, time.perf_counter() - t0


def whole_command(mission: str, runs: int, jobs: int, first_seed: int, particles, repeat: int) -> dict:
    """Time ``pipebot simulate`` as a user runs it, for --jobs 1 and --jobs J (alternated)."""
    def run(j: int, out: Path) -> float:
        cmd = [sys.executable, "-m", "pipebot", "simulate", mission, "--runs", str(runs), "--jobs", str(j),
               "--seed", str(first_seed), "--out", str(out), "--json", "--force"]
        if particles:
            cmd += ["--particles", str(particles)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        if proc.returncode not in (0, 1):
            raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr}")
        return wall

    def summaries(out: Path) -> list[dict]:
        return [cp.without_timing(json.loads((d / "summary.json").read_text()))
                for d in sorted((out / "runs").iterdir())]

    rounds = []
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        for k in range(repeat):
            a, b = Path(tmp) / f"j1-{k}", Path(tmp) / f"j{jobs}-{k}"
            t1 = run(1, a)
            tj = run(jobs, b)
            agg = json.loads((b / "aggregate.json").read_text())
            rounds.append({"loadavg_1min": round(os.getloadavg()[0], 2), "jobs_1_s": round(t1, 3),
                           f"jobs_{jobs}_s": round(tj, 3), "ratio": round(tj / t1, 3),
                           "identical": summaries(a) == summaries(b) and len(summaries(a)) == runs,
                           f"jobs_{jobs}_campaign": agg.get("campaign")})
    best1 = min(r["jobs_1_s"] for r in rounds)
    bestj = min(r[f"jobs_{jobs}_s"] for r in rounds)
    return {"rounds": rounds, "best_s": {"jobs_1": best1, f"jobs_{jobs}": bestj},
            "ratio_best": round(bestj / best1, 3), "identical": all(r["identical"] for r in rounds)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "bend-90.yaml"))
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--particles", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=3, help="rounds of (jobs 1, jobs J), alternated")
    ap.add_argument("--no-in-process", action="store_true", help="time the whole commands only")
    args = ap.parse_args()
    command = whole_command(args.mission, args.runs, args.jobs, args.first_seed, args.particles, args.repeat)
    if args.no_in_process:
        print(json.dumps({"mission": args.mission, "runs": args.runs, "jobs": args.jobs,
                          "cpu_count": os.cpu_count(), "whole_command": command}, indent=2))
        return

    loaded = load_mission(args.mission)
    plan = plan_loaded(loaded)
    context = cp.WorkerContext(loaded.text, cp.RunOptions(n_particles=args.particles),
                               map_range_table(plan), loaded.file)
    seeds = cp.campaign_seeds(args.first_seed, args.runs)
    rounds = []
    for _ in range(args.repeat):  # alternate, so that other work on the machine hits both alike
        headroom = parallel_headroom(args.jobs)
        load = os.getloadavg()[0]
        one, one_total = timed(context, seeds, cp.InlineExecutor())
        many, many_total = timed(context, seeds, cp.ProcessExecutor(args.jobs))
        a = [cp.without_timing(s) for s in one.summaries]
        b = [cp.without_timing(s) for s in many.summaries]
        rounds.append({
            "loadavg_1min": round(load, 2),
            "parallel_headroom": round(headroom, 2),
            "jobs_1": {"startup_s": round(one.startup_s, 3), "wall_s": round(one.wall_time_s, 3),
                       "total_s": round(one_total, 3),
                       "sum_run_wall_s": round(sum(s["wall_time_s"] for s in one.summaries), 3)},
            f"jobs_{args.jobs}": {"startup_s": round(many.startup_s, 3), "wall_s": round(many.wall_time_s, 3),
                                  "total_s": round(many_total, 3),
                                  "sum_run_wall_s": round(sum(s["wall_time_s"] for s in many.summaries), 3)},
            "ratio_wall": round(many.wall_time_s / one.wall_time_s, 3),
            "identical": a == b and len(a) == args.runs,
        })
    key = f"jobs_{args.jobs}"
    best_one = min(r["jobs_1"]["wall_s"] for r in rounds)
    best_many = min(r[key]["wall_s"] for r in rounds)
    agg = cp.aggregate(many.summaries, seeds=seeds)
    print(json.dumps({
        "mission": plan.mission.name,
        "runs": args.runs,
        "jobs": args.jobs,
        "cpu_count": os.cpu_count(),
        "rounds": rounds,
        "best_wall_s": {"jobs_1": best_one, key: best_many},
        "ratio_best_wall": round(best_many / best_one, 3),
        "identical": all(r["identical"] for r in rounds),
        "success_rate": agg["success"]["rate"],
        "whole_command": command,
    }, indent=2))

if __name__ == "__main__":
    main()

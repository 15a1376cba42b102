"""The route suite on real networks (issue 14, item 6): seeded routes from wntr's networks, run as campaigns.

1. **Draw** ``--routes-per-network`` routes (default 10) from each of ``--networks`` (default ky4,
   ky10, Net3, Net6: 40 routes) by the seeded rule of ``benchmarks/network_routes.py``: node pairs
   drawn with ``numpy.random.default_rng([--seed, crc32(network)])`` among the junctions the default
   robot fits, planned and imported with :mod:`pipebot.io.network_import`, accepted when the
   planned route is 1 km to ``--max-length-m`` (default 4 km) long and new. ``--only-draw`` prints
   the routes (a table on stderr, JSON on stdout) and exits.
2. **Write** each route's mission with the suite's scenario added (``map_length_error_frac: 0.05``,
   ``dropout_prob: 0.10``, ``spurious_prob: 0.02``, in water, the default IMU or
   the overrides in ``network_routes.IMU_SENSORS``) to ``OUT/missions/route-XX.yaml``, and the
   routes to ``OUT/routes.json``. OUT is ``--out`` (default ``benchmarks/out/networks-<UTC time>``);
   an existing folder is never overwritten without ``--force``; ``--resume`` continues one.
3. **Run** each route as a campaign through the command line, so that it uses the campaign
   machinery (``--jobs`` worker processes, or a Dask scheduler)::

       python -m pipebot simulate OUT/missions/route-XX.yaml --runs S --seed 0 --jobs J \
           --out OUT/route-XX --json [--scheduler ADDRESS] [--timeseries]

   ``--resume`` skips the routes whose campaign finished (its ``aggregate.json`` has all S runs).
   Each route's wall time is printed as it finishes (stderr); its stderr is kept in
   ``OUT/logs/route-XX.log``.
4. **Table**: from the runs' summaries (``OUT/route-XX/runs/seed-*/summary.json``), per network and
   overall: routes, runs, successes, success rate with its 95 % Wilson interval, failures by
   reason, wrong turns (the summaries' ``wrong_turns``), turns begun more than 0.25 m from their
   fitting (turning CT entries whose ``switch_errors_m`` exceeds 0.25 m in magnitude), the
   largest localization error of each run (``localization_max_error_m``) p50/p99, and the
   magnitude of the switch error p50/p99 per fitting (CT entry i of the planned mission gives the
   type and the action of ``switch_errors_m[i]``: ``bend``, ``tee/run``, ``tee/branch``,
   ``cross/run``, ``cross/branch``, ``reducer``) and per type. A table (rich) goes to stderr;
   the whole result as JSON to stdout and to ``OUT/suite.json``, with the issue's "done when"
   checked (>= 200 runs, >= 99 % success, Wilson lower bound >= 0.97, no turn begun more than
   0.25 m from its fitting, no ``lost``).

Run it niced on a shared machine (a 2-km route of 5 seeds takes a few minutes on 2 cores)::

    nice -n 19 python benchmarks/bench_networks.py --jobs 2 --out /work/netsuite-before
    python benchmarks/bench_networks.py --only-draw
    python benchmarks/bench_networks.py --networks ky4 Net3 --routes-per-network 2 --seeds-per-route 2
    python benchmarks/bench_networks.py --out DIR --resume --jobs 2
    python benchmarks/bench_networks.py --scheduler tcp://HOST:8786
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import network_routes as nr  # noqa: E402  (the rule, beside this script)

SUITE_VERSION = 1
TURN_TOLERANCE_M = 0.25
"""A turn begun farther than this from its fitting is a wrong turn (the issue's "done when")."""
DONE_WHEN = {"min_runs": 200, "min_success_rate": 0.99, "min_ci95_low": 0.97}
FITTING_ORDER = ("bend", "tee/run", "tee/branch", "cross/run", "cross/branch", "reducer")
TYPE_ORDER = ("bend", "tee", "cross", "reducer")


# ------------------------------------------------------------------------------------- options


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--networks", nargs="+", default=list(nr.DEFAULT_NETWORKS), metavar="NET",
                    help="networks (wntr's shipped names or .inp paths; default: %(default)s)")
    ap.add_argument("--routes-per-network", type=int, default=nr.ROUTES_PER_NETWORK, metavar="N")
    ap.add_argument("--seeds-per-route", type=int, default=5, metavar="S",
                    help="runs per route: seeds --first-seed .. +S-1 (default: %(default)s)")
    ap.add_argument("--first-seed", type=int, default=0, help="first simulation seed of every route")
    ap.add_argument("--seed", type=int, default=0, help="the route rule's seed (default: %(default)s)")
    ap.add_argument("--min-length-m", type=float, default=nr.MIN_LENGTH_M, help=argparse.SUPPRESS)
    ap.add_argument("--max-length-m", type=float, default=nr.MAX_LENGTH_M,
                    help="longest route accepted [m] (default: %(default)s)")
    ap.add_argument("--max-draws", type=int, default=nr.MAX_DRAWS, help=argparse.SUPPRESS)
    ap.add_argument("--jobs", type=int, default=1, help="worker processes per campaign")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run the campaigns on a Dask scheduler (--jobs is then ignored)")
    ap.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="output folder (default benchmarks/out/networks-<UTC time>)")
    ap.add_argument("--force", action="store_true", help="replace an existing suite folder")
    ap.add_argument("--resume", action="store_true",
                    help="continue the suite in --out: keep its routes, skip finished campaigns")
    ap.add_argument("--only-draw", action="store_true", help="print the routes and exit")
    ap.add_argument("--timeseries", action="store_true",
                    help="also write each run's time series and events (for failure analysis)")
    ap.add_argument("--particles", type=int, default=None, help="override the filter's particles")
    args = ap.parse_args(argv)
    errors = []
    if args.routes_per_network < 1:
        errors.append("--routes-per-network must be >= 1")
    if args.seeds_per_route < 2:
        errors.append("--seeds-per-route must be >= 2 (each route runs as a campaign; `pipebot simulate "
                      "--runs 1` is a single run, without the campaign's aggregate)")
    if args.jobs < 1:
        errors.append("--jobs must be >= 1")
    if args.seed < 0 or args.first_seed < 0:
        errors.append("--seed and --first-seed must be >= 0")
    if not args.min_length_m <= args.max_length_m:
        errors.append(f"--max-length-m must be >= {args.min_length_m:g}")
    if args.resume and args.force:
        errors.append("--resume and --force exclude each other")
    if args.resume and args.out is None:
        errors.append("--resume needs --out DIR")
    if errors:
        ap.error("; ".join(errors))
    return args


def _err(msg: str) -> None:
    print(f"bench_networks: {msg}", file=sys.stderr, flush=True)


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def route_id(k: int, n: int) -> str:
    return f"route-{k:0{max(2, len(str(n)))}d}"


# --------------------------------------------------------------------------------------- draw


def draw(args, now: datetime) -> tuple[list[dict], list[dict]]:
    """Draw the routes; returns (route records with their suite mission text, per-network draws)."""
    draws = nr.draw_suite(args.networks, args.routes_per_network, seed=args.seed,
                          min_length_m=args.min_length_m, max_length_m=args.max_length_m,
                          max_draws=args.max_draws, now=now)
    routes = [r for d in draws for r in d.routes]
    records = []
    for k, r in enumerate(routes, start=1):
        rec = {"id": route_id(k, len(routes)), **r.as_dict()}
        rec["mission_text"] = nr.suite_mission_text(r.text)
        records.append(rec)
    for d in draws:
        if len(d.routes) < args.routes_per_network:
            _err(f"{d.network}: only {len(d.routes)} of {args.routes_per_network} routes after "
                 f"{d.draws} draws")
    return records, [d.as_dict() for d in draws]


def print_routes(records: list[dict], draws: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="Routes drawn", title_justify="left")
    for col in ("route", "network", "from", "to", "km", "bends", "tees (run/branch)",
                "crosses (run/branch)", "reducers", "D [mm]"):
        t.add_column(col, justify="right" if col in ("km", "bends", "reducers") else "left")
    for r in records:
        c, x = r["configurations"], r["junction_exits"]
        t.add_row(r["id"], r["network"], r["from"], r["to"], f"{r['length_m'] / 1000:.2f}",
                  str(c.get("bend", 0)), f"{x.get('tee_run', 0)}/{x.get('tee_branch', 0)}",
                  f"{x.get('cross_run', 0)}/{x.get('cross_branch', 0)}", str(c.get("reducer", 0)),
                  ",".join(str(d) for d in r["diameters_mm"]))
    con = Console(stderr=True, width=140)
    con.print(t)
    for d in draws:
        rej = ", ".join(f"{k} {v}" for k, v in d["rejected"].items()) or "none"
        con.print(f"{d['network']}: {d['accepted']} routes from {d['draws']} draws among "
                  f"{d['candidates']} junctions; rejected: {rej}")


# ---------------------------------------------------------------------------------- folder


def prepare_out(args, now: datetime) -> Path:
    out = args.out or (ROOT / "benchmarks" / "out" / f"networks-{now.strftime('%Y%m%dT%H%M%SZ')}")
    if args.resume:
        if not (out / "routes.json").is_file():
            raise SystemExit(_fail(f"--resume: {out} holds no suite (no routes.json)"))
        return out
    if out.exists():
        if not args.force:
            raise SystemExit(_fail(f"{out} exists; pass --force to replace it or --resume to continue it"))
        if any(out.iterdir()) and not (out / "routes.json").is_file():
            raise SystemExit(_fail(f"{out} is not empty and holds no suite (no routes.json): not replaced"))
        shutil.rmtree(out)
    out.mkdir(parents=True)
    return out


def _fail(msg: str) -> int:
    _err(msg)
    return 2


# ------------------------------------------------------------------------------------ running


def campaign_command(mission: Path, out: Path, args) -> list[str]:
    cmd = [sys.executable, "-m", "pipebot", "simulate", str(mission),
           "--runs", str(args.seeds_per_route), "--seed", str(args.first_seed),
           "--out", str(out), "--json"]
    if args.scheduler:
        cmd += ["--scheduler", args.scheduler]
    else:
        cmd += ["--jobs", str(args.jobs)]
    if args.timeseries:
        cmd.append("--timeseries")
    if args.particles is not None:
        cmd += ["--particles", str(args.particles)]
    return cmd


def finished(camp: Path, args) -> bool:
    """The campaign in ``camp`` ran every seed asked for."""
    try:
        agg = json.loads((camp / "aggregate.json").read_text())
    except (OSError, ValueError):
        return False
    want = list(range(args.first_seed, args.first_seed + args.seeds_per_route))
    return (not agg.get("interrupted") and agg.get("runs_completed") == len(want)
            and agg.get("first_seed") == want[0] and agg.get("last_seed") == want[-1])


def run_routes(out: Path, records: list[dict], args) -> tuple[dict, bool]:
    """Run every route's campaign; returns ({route id: timing record}, interrupted)."""
    (out / "logs").mkdir(exist_ok=True)
    timing_path = out / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
    n = len(records)
    for k, r in enumerate(records, start=1):
        rid = r["id"]
        camp = out / rid
        head = f"[{k}/{n}] {rid} {r['network']} {r['from']} -> {r['to']} {r['length_m'] / 1000:.2f} km"
        if args.resume and finished(camp, args):
            _err(f"{head}: finished before, skipped")
            continue
        cmd = campaign_command(out / "missions" / f"{rid}.yaml", camp, args)
        if camp.exists():
            cmd.append("--force")  # an unfinished campaign (resume): run it again
        t0 = time.perf_counter()
        with open(out / "logs" / f"{rid}.log", "w", encoding="utf-8") as log:
            log.write(" ".join(cmd) + "\n")
            log.flush()
            try:
                proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=log, text=True, cwd=ROOT)
            except KeyboardInterrupt:
                _err(f"{head}: interrupted")
                return timing, True
        wall = time.perf_counter() - t0
        if proc.returncode == 130:
            _err(f"{head}: interrupted")
            return timing, True
        rec = {"wall_s": round(wall, 1), "returncode": proc.returncode, "command": cmd}
        if proc.returncode != 0:
            _err(f"{head}: the campaign exited {proc.returncode} after {wall:.0f} s "
                 f"(see {out / 'logs' / (rid + '.log')})")
        else:
            agg = json.loads(proc.stdout)
            c = agg.get("campaign", {})
            rec.update({"startup_s": c.get("startup_s"), "runs_wall_s": c.get("wall_time_s"),
                        "executor": c.get("executor"), "workers": c.get("workers")})
            fails = ", ".join(f"{f} {v}" for f, v in agg["failures"].items())
            sim = agg["metrics"]["sim_time_s"]["p50"] or 0.0
            _err(f"{head}: {agg['success']['count']}/{agg['runs_completed']} ok"
                 f"{' (' + fails + ')' if fails else ''}, {wall:.0f} s wall "
                 f"(start-up {c.get('startup_s') or 0:.0f} s), {sim / 3600:.1f} h robot time per run")
        timing[rid] = rec
        _write_json(timing_path, timing)
    return timing, False


# -------------------------------------------------------------------------------------- table


def fitting_key(entry) -> str:
    """``bend``, ``tee/run``, ``tee/branch``, ``cross/run``, ``cross/branch``, ``reducer``."""
    t = entry.type.value
    if t in ("tee", "cross"):
        return f"{t}/{'run' if entry.action.value == 'straight' else 'branch'}"
    return t


def route_entries(mission_text: str) -> list[tuple[str, str, bool]]:
    """(type, fitting key, turning) of each CT entry of the planned mission (the end excluded)."""
    from pipebot.io.mission_file import load_mission_text, plan_loaded

    plan = plan_loaded(load_mission_text(mission_text, "<suite mission>"))
    return [(e.type.value, fitting_key(e), e.action.value.startswith("turn")) for e in plan.route.ct[:-1]]


def read_summaries(camp: Path) -> list[dict]:
    out = []
    for p in sorted((camp / "runs").glob("seed-*/summary.json")):
        out.append(json.loads(p.read_text()))
    return out


def _pct(values) -> dict:
    from pipebot.io.campaign import percentile_summary

    s = percentile_summary(values, digits=4)
    return {k: s[k] for k in ("n", "p50", "p99", "max")}


def group_stats(rows: list[dict]) -> dict:
    """Statistics of a group of routes; ``rows``: per route, its record, entries and summaries."""
    from pipebot.io.campaign import wilson_interval

    runs = [s for r in rows for s in r["summaries"]]
    n = len(runs)
    k = sum(1 for s in runs if s["success"])
    ci = wilson_interval(k, n)
    failures = Counter(s["failure"] or "unknown" for s in runs if not s["success"])
    by_type: dict[str, list[float]] = {}
    by_fitting: dict[str, list[float]] = {}
    far = 0
    for r in rows:
        entries = r["entries"]
        for s in r["summaries"]:
            errs = s.get("switch_errors_m") or []
            if len(errs) != len(entries):
                raise ValueError(f"{r['id']} seed {s['seed']}: {len(errs)} switch errors for "
                                 f"{len(entries)} CT entries")
            for (typ, fit, turning), e in zip(entries, errs, strict=True):
                if e is None:
                    continue
                by_type.setdefault(typ, []).append(abs(e))
                by_fitting.setdefault(fit, []).append(abs(e))
                if turning and abs(e) > TURN_TOLERANCE_M:
                    far += 1
    order = {k: i for i, k in enumerate(FITTING_ORDER + TYPE_ORDER)}
    return {
        "routes": len(rows),
        "route_km": round(sum(r["route"]["length_m"] for r in rows) / 1000, 3),
        "runs": n,
        "successes": k,
        "success_rate": round(k / n, 6) if n else None,
        "ci95": [round(ci[0], 6), round(ci[1], 6)] if ci else None,
        "failures": dict(sorted(failures.items(), key=lambda kv: (-kv[1], kv[0]))),
        "wrong_turns": sum(int(s.get("wrong_turns") or 0) for s in runs),
        "turns_beyond_0_25_m": far,
        "localization_max_error_m": _pct(s.get("localization_max_error_m") for s in runs),
        "abs_switch_error_m_by_fitting": {f: _pct(v) for f, v in sorted(by_fitting.items(), key=lambda kv: order.get(kv[0], 99))},
        "abs_switch_error_m_by_type": {t: _pct(v) for t, v in sorted(by_type.items(), key=lambda kv: order.get(kv[0], 99))},
    }


def suite_table(out: Path, records: list[dict]) -> tuple[dict, list[dict]]:
    """(stats per network and overall, per-route stats) from the runs' summaries under ``out``."""
    rows = []
    for r in records:
        summaries = read_summaries(out / r["id"])
        rows.append({"id": r["id"], "route": r, "entries": route_entries(r["mission_text"]),
                     "summaries": summaries})
    networks = list(dict.fromkeys(r["network"] for r in records))
    table = {net: group_stats([x for x in rows if x["route"]["network"] == net]) for net in networks}
    table["overall"] = group_stats(rows)
    per_route = []
    for x in rows:
        g = group_stats([x])
        per_route.append({"id": x["id"], "network": x["route"]["network"], "from": x["route"]["from"],
                          "to": x["route"]["to"], "length_m": x["route"]["length_m"],
                          "runs": g["runs"], "successes": g["successes"], "failures": g["failures"],
                          "wrong_turns": g["wrong_turns"], "turns_beyond_0_25_m": g["turns_beyond_0_25_m"],
                          "failed_seeds": {str(s["seed"]): s["failure"] for s in x["summaries"] if not s["success"]}})
    return table, per_route


def done_when(overall: dict) -> dict:
    """The issue's "done when" on the overall statistics."""
    checks = {
        "runs >= 200": overall["runs"] >= DONE_WHEN["min_runs"],
        "success >= 99 %": (overall["success_rate"] or 0.0) >= DONE_WHEN["min_success_rate"],
        "Wilson low >= 0.97": bool(overall["ci95"]) and overall["ci95"][0] >= DONE_WHEN["min_ci95_low"],
        "no turn begun > 0.25 m from its fitting": overall["turns_beyond_0_25_m"] == 0 and overall["wrong_turns"] == 0,
        "no lost": overall["failures"].get("lost", 0) == 0,
    }
    return {"checks": checks, "met": all(checks.values())}


def _p(s: dict, digits: int = 2) -> str:
    if not s or not s.get("n"):
        return "-"
    return f"{s['p50']:.{digits}f} / {s['p99']:.{digits}f}"


def print_table(table: dict, check: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console(stderr=True, width=160)
    t = Table(title="Route suite: outcomes", title_justify="left")
    for col in ("network", "routes", "km", "runs", "success", "rate", "Wilson 95 %", "failures",
                "wrong turns", "turns >0.25 m", "max loc err p50 / p99 [m]"):
        t.add_column(col, justify="left" if col in ("network", "failures") else "right")
    for net, g in table.items():
        ci = g["ci95"]
        t.add_row(net, str(g["routes"]), f"{g['route_km']:.1f}", str(g["runs"]), str(g["successes"]),
                  f"{100 * g['success_rate']:.1f} %" if g["runs"] else "-",
                  f"{100 * ci[0]:.1f}-{100 * ci[1]:.1f} %" if ci else "-",
                  ", ".join(f"{k} {v}" for k, v in g["failures"].items()) or "-",
                  str(g["wrong_turns"]), str(g["turns_beyond_0_25_m"]), _p(g["localization_max_error_m"]),
                  end_section=net == list(table)[-2])
    con.print(t)
    s = Table(title="|switch error| p50 / p99 [m] (n) by fitting", title_justify="left")
    s.add_column("network")
    fittings = [f for f in FITTING_ORDER if any(f in g["abs_switch_error_m_by_fitting"] for g in table.values())]
    for f in fittings:
        s.add_column(f, justify="right")
    for net, g in table.items():
        cells = []
        for f in fittings:
            v = g["abs_switch_error_m_by_fitting"].get(f)
            cells.append(f"{_p(v, 3)} ({v['n']})" if v and v["n"] else "-")
        s.add_row(net, *cells, end_section=net == list(table)[-2])
    con.print(s)
    con.print("done when: " + "; ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in check["checks"].items()))


# --------------------------------------------------------------------------------------- main


def main(argv=None) -> int:
    args = parse_args(argv)
    now = datetime.now(timezone.utc).replace(microsecond=0)
    t0 = time.perf_counter()
    if args.only_draw:
        records, draws = draw(args, now)
        print_routes(records, draws)
        print(json.dumps({"rule": rule(args), "draws": draws,
                          "routes": [{k: v for k, v in r.items() if k != "mission_text"} for r in records]},
                         indent=2))
        return 0
    try:
        out = prepare_out(args, now)
    except SystemExit as exc:
        return int(exc.code)
    if args.resume:
        saved = json.loads((out / "routes.json").read_text())
        records, draws = saved["routes"], saved["draws"]
        for r in records:
            r["mission_text"] = (out / "missions" / f"{r['id']}.yaml").read_text(encoding="utf-8")
        _err(f"resuming {out}: {len(records)} routes (rule {saved['rule']})")
    else:
        records, draws = draw(args, now)
        (out / "missions").mkdir()
        for r in records:
            (out / "missions" / f"{r['id']}.yaml").write_text(r["mission_text"], encoding="utf-8")
        _write_json(out / "routes.json", {"rule": rule(args), "drawn_utc": now.isoformat(), "draws": draws,
                                          "routes": [{k: v for k, v in r.items() if k != "mission_text"}
                                                     for r in records]})
    print_routes(records, draws)
    _err(f"{'loaded' if args.resume else 'drew'} {len(records)} routes in {time.perf_counter() - t0:.0f} s; running "
         f"{args.seeds_per_route} seeds each into {out}")
    timing, interrupted = run_routes(out, records, args)
    table, per_route = suite_table(out, records)
    for pr in per_route:
        pr["wall_s"] = timing.get(pr["id"], {}).get("wall_s")
    check = done_when(table["overall"])
    result = {
        "suite_version": SUITE_VERSION,
        "rule": rule(args),
        "scenario": dict(nr.SCENARIO),
        "medium": nr.MEDIUM,
        "imu": nr.IMU_SENSORS,
        "seeds_per_route": args.seeds_per_route,
        "first_seed": args.first_seed,
        "executor": {"scheduler": args.scheduler} if args.scheduler else {"jobs": args.jobs},
        "pipebot_version": _version(),
        "git_commit": _git_commit(),
        "out": str(out),
        "interrupted": interrupted,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        "table": table,
        "done_when": check,
        "draws": draws,
        "routes": per_route,
    }
    _write_json(out / "suite.json", result)
    print_table(table, check)
    _err(f"wall time {result['wall_time_s'] / 60:.1f} min; results in {out / 'suite.json'}")
    print(json.dumps(result, indent=2))
    return 130 if interrupted else 0


def rule(args) -> dict:
    return {"networks": list(args.networks), "routes_per_network": args.routes_per_network,
            "seed": args.seed, "min_length_m": args.min_length_m, "max_length_m": args.max_length_m,
            "max_draws": args.max_draws, "module": "benchmarks/network_routes.py"}


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("pipebot")
    except Exception:  # noqa: BLE001 - informational only
        return "?"


def _git_commit() -> str | None:
    try:
        p = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT,
                           timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "pipebot"], capture_output=True,
                               text=True, cwd=ROOT, timeout=10).stdout.strip()
        return p.stdout.strip() + ("+dirty" if dirty else "") if p.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


if __name__ == "__main__":
    sys.exit(main())

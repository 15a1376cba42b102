"""Cost and accuracy of the map's range table, on the 1 km reference mission and a 14.6 km route.

For each route: the table's casting time with no table cache (``mission_range_table``, wall and
CPU seconds; numba's kernels are compiled or loaded from its cache by a warm-up first, timed
apart), its grid points and the points actually cast; then its accuracy against an independent
reference at ``--positions`` random arc lengths (seeded) within reach of a fitting (elsewhere the
reading is a plain pipe's, the same everywhere): the same geometry and echo rule, the beam as a
dense uniform cone (``--azimuths`` x ``--rings`` rays and the axis, no refinement), cast by the
compiled kernel (which the tests check ray by ray against the numpy reference caster,
``tests/core/sensing/reference_cast.py``). Reported: the largest and the 99.9th percentile of
|table - reference|, and the worst positions checked again with a cone 4x denser each way
(``worst_recheck``: a reference that misses a thin patch of echoing rays shows up there).

The routes: ``missions/network-reference-1km.yaml``; ky4 from O-Pump-2 to T-3 (14.6 km, 118
configurations), imported by the script into a temporary folder when wntr is installed (else
skipped); with ``--all``, also every other shipped mission and ky4 from J-246 to J-5.

``before`` holds the figures measured with the previous casting (8 rays per ring, every grid point
cast) on this machine (2 shared cores) before this change: they are constants, not re-measured.

    python benchmarks/bench_tables.py [--positions N] [--seed S] [--jobs J] [--all] [--no-ky4]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pipebot.core.sensing import casting, rays, table_blocks, table_casting
from pipebot.core.sensing import range_table as rt
from pipebot.core.sensing.beams import Beam, beam_poses, cast_range
from pipebot.core.sensing.ranger import RangerModel
from pipebot.core.sensing.walls import pipe_geometry
from pipebot.io import cache
from pipebot.io.mission_file import load_mission, plan_loaded

ROOT = Path(__file__).resolve().parents[1]

# The previous casting (commit e9be194) on this machine, CPU seconds of mission_range_table with no
# cache (the machine was shared: wall times were up to 30x longer), and its accuracy as issue 15
# reported it against a dense cone.
BEFORE = {
    "network-reference-1km": {"cpu_s": 19.8, "grid_points": 19319, "points_cast": 19319},
    "ky4-O-Pump-2-T-3": {"cpu_s": 157.9, "grid_points": 183104, "points_cast": 183104},
    "accuracy_issue_15": {"elbow_90_max_m": 0.046, "tee_run_max_m": 0.038,
                          "flicker_max_m": 1.33, "flicker_share": 0.003},
}


def dense_cone(beam: Beam, n_azimuth: int, n_rings: int) -> np.ndarray:
    """(1 + n_rings * n_azimuth, 3) ray directions as components along the beam's axis, e1, e2."""
    b = np.linspace(0.0, beam.half_cone_rad, n_rings + 1)[1:]
    phi = 2.0 * np.pi * np.arange(n_azimuth) / n_azimuth
    comps = np.empty((n_rings, n_azimuth, 3))
    comps[..., 0] = np.cos(b)[:, None]
    comps[..., 1] = np.sin(b)[:, None] * np.cos(phi)[None, :]
    comps[..., 2] = np.sin(b)[:, None] * np.sin(phi)[None, :]
    return np.vstack([[1.0, 0.0, 0.0], comps.reshape(-1, 3)])


def reference(route, geometry, beam: Beam, s_m, n_azimuth: int, n_rings: int) -> np.ndarray:
    """The beam's reading at ``s_m`` over a dense uniform cone (geometric metres)."""
    origins, frames = beam_poses(route, beam, s_m)
    rows, kinds = geometry.packed
    out = np.empty(origins.shape[0])
    casting.cone_min_kernel(rows, kinds, origins, frames, dense_cone(beam, n_azimuth, n_rings),
                            beam.max_range_m, math.cos(beam.incidence_limit_rad), out,
                            *rays.scratch(len(geometry.primitives)))
    r = np.where(np.isfinite(out), np.maximum(out, beam.min_range_m), beam.max_range_m)
    return np.minimum(r, beam.max_range_m)


def beams_of(plan):
    sensors = plan.mission.sensors
    models = [RangerModel.from_config(u, sensors) for u in sensors.ultrasonic]
    beams = [Beam.from_config(u, range_scale=1.0 / m.reading_per_metre)
             for u, m in zip(sensors.ultrasonic, models, strict=True)]
    return beams, np.array([m.reading_per_metre for m in models])


def feature_positions(route, beams, n: int, rng) -> np.ndarray:
    """``n`` arc lengths drawn uniformly over the stretches within reach of a block."""
    reaches = [rt.beam_reach(b) for b in beams]
    ahead, behind = max(r[0] for r in reaches), max(r[1] for r in reaches)
    win = table_blocks._windows(table_blocks._blocks(route), ahead, behind)
    win = np.clip(win, 0.0, route.length_m)
    merged = []
    for a, b in win:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    merged = np.array(merged)
    length = merged[:, 1] - merged[:, 0]
    u = rng.uniform(0.0, float(length.sum()), n)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    k = np.clip(np.searchsorted(cum, u, side="right") - 1, 0, len(merged) - 1)
    return np.sort(merged[k, 0] + (u - cum[k]))


def measure(name: str, mission_path: Path, args) -> dict:
    plan = plan_loaded(load_mission(mission_path))
    route = plan.route
    beams, per_metre = beams_of(plan)
    n_cast = [0]
    cast_method = table_casting._Caster.cast_near

    def counted(self, s_m, *more):
        n_cast[0] += int(np.asarray(s_m).size)
        return cast_method(self, s_m, *more)

    table_casting._Caster.cast_near = counted
    try:
        t, c = time.perf_counter(), time.process_time()
        table = rt.mission_range_table(route, plan.mission.sensors, jobs=args.jobs)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
    finally:
        table_casting._Caster.cast_near = cast_method
    out = {"route_m": round(route.length_m, 1), "configurations": len(route.ct),
           "grid_points": int(table.s_m.size), "wall_s": round(wall, 2),
           "points_cast": n_cast[0] if args.jobs == 1 else None}
    if args.jobs == 1:
        out["cpu_s"] = round(cpu, 2)
    if args.positions > 0:
        out["accuracy"] = accuracy(route, beams, per_metre, table, args)
    return out


def accuracy(route, beams, per_metre, table, args) -> dict:
    rng = np.random.default_rng(args.seed)
    reaches = [rt.beam_reach(b) for b in beams]
    geometry = pipe_geometry(route, open_length_m=max(max(r) for r in reaches) + 2.0)
    s = feature_positions(route, beams, args.positions, rng)
    res = {"positions": int(s.size), "reference_cone": [args.azimuths, args.rings]}
    for k, beam in enumerate(beams):
        ref = reference(route, geometry, beam, s, args.azimuths, args.rings)
        tab = table.expected(s, k) / per_metre[k]
        direct = cast_range(route, beam, s, geometry=geometry)
        err = np.abs(tab - ref)
        worst = np.argsort(-err)[:args.recheck]
        dense4 = reference(route, geometry, beam, s[worst], 4 * args.azimuths, 4 * args.rings)
        res[beam.name] = {
            "max_m": round(float(err.max()), 4),
            "p999_m": round(float(np.quantile(err, 0.999)), 4),
            "p99_m": round(float(np.quantile(err, 0.99)), 4),
            "share_over_1cm": round(float(np.mean(err > 0.01)), 4),
            "direct_cast_max_m": round(float(np.max(np.abs(direct - ref))), 4),
            "worst_recheck": [{"s_m": round(float(s[i]), 3), "table_m": round(float(tab[i]), 4),
                               "reference_m": round(float(ref[i]), 4),
                               "reference_4x_m": round(float(d4), 4)}
                              for i, d4 in zip(worst, dense4, strict=True)],
            "max_vs_4x_on_worst_m": round(float(np.max(np.abs(tab[worst] - dense4))), 4),
        }
    return res


def import_ky4(folder: Path, start: str, goal: str) -> Path | None:
    try:
        import wntr  # noqa: F401
    except ImportError:
        return None
    path = folder / f"ky4-{start}-{goal}.yaml"
    subprocess.run([sys.executable, "-m", "pipebot", "import-network", "ky4", "--from", start,
                    "--to", goal, "-o", str(path)], check=True, capture_output=True)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--positions", type=int, default=2000, help="random positions per route (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for the casting")
    ap.add_argument("--azimuths", type=int, default=360, help="reference cone: rays per ring")
    ap.add_argument("--rings", type=int, default=150, help="reference cone: rings")
    ap.add_argument("--recheck", type=int, default=5, help="worst positions checked with a 4x cone")
    ap.add_argument("--all", action="store_true", help="also the other shipped missions and ky4 J-246 -> J-5")
    ap.add_argument("--no-ky4", action="store_true", help="skip the imported ky4 routes")
    args = ap.parse_args()

    t = time.perf_counter()
    from pipebot.core.geometry.route import PieceSpec, compile_route

    warm = compile_route([PieceSpec("straight", "warm", length_m=3.0, diameter_m=0.3),
                          PieceSpec("end", "end", end_kind="cap")])
    cast_range(warm, Beam(), [1.0])
    result = {"kernels_compile_or_load_s": round(time.perf_counter() - t, 2),
              "table_cache_format": cache.TABLE_FORMAT, "jobs": args.jobs, "routes": {}}
    routes = [("network-reference-1km", ROOT / "missions" / "network-reference-1km.yaml")]
    with tempfile.TemporaryDirectory() as tmp:
        if not args.no_ky4:
            p = import_ky4(Path(tmp), "O-Pump-2", "T-3")
            if p is None:
                result["ky4"] = "skipped: wntr is not installed (pip install 'pipebot[networks]')"
            else:
                routes.append(("ky4-O-Pump-2-T-3", p))
                if args.all:
                    routes.append(("ky4-J-246-J-5", import_ky4(Path(tmp), "J-246", "J-5")))
        if args.all:
            routes += [(p.stem, p) for p in sorted((ROOT / "missions").glob("*.yaml"))
                       if p.stem != "network-reference-1km"]
        for name, path in routes:
            result["routes"][name] = measure(name, path, args)
            if name in BEFORE:
                before = BEFORE[name]
                now = result["routes"][name]
                now["before"] = before
                if "cpu_s" in now:
                    now["cpu_speedup"] = round(before["cpu_s"] / max(now["cpu_s"], 1e-9), 1)
            print(json.dumps({name: result["routes"][name]}), file=sys.stderr, flush=True)
    result["before_accuracy_issue_15"] = BEFORE["accuracy_issue_15"]
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Localisation accuracy of the particle filter: the figures of docs/localization.md.

Sweeps over the harness of ``tests/core/test_pf.py`` (a kinematic drive along a 22 m route in the
style of the shipped missions: 90 deg elbow, tee along its run, 90 deg elbow R/D 1, end cap; truth
straights +-5 %, HC-SR04 in air at 16 Hz, 0.1 m/s, N = 1000), more seeds than the tests use:

- ``in_reach``: 24 runs (6 map-error draws x 4 seeds): the largest error while the next
  configuration is within the ranger's reach, and windows signalled away from the robot;
- ``global``: 8 runs from a uniform prior: travel until the error stays below 5 cm (while the next
  configuration is in reach), against the second fitting's entry;
- ``kidnap``: the tests' two kidnaps and two more destinations, 4 map-error draws each: error at
  the next fitting's entry;
- ``kidnap_sweep``: 10 destinations x 2 kidnap times x 4 map-error draws: recovered (< 5 cm) at the
  next fitting's entry, and at the one after where the run reaches it; with the distance to the
  next entry and the coast to the first place where the map's table has an echo;
- ``switch_200``: the slow test's 200 runs (10 map-error draws x 20 seeds, a 17 m route).

Prints JSON. Run from the repository's root: ``python benchmarks/accuracy_pf.py`` (~1 min);
``--sweep-particles 10000`` runs the kidnap sweep with more particles (sampling misses vanish).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.core.test_pf import (  # noqa: E402
    TOL_M,
    Scene,
    _plan,
    drive,
    switch_runs,
    visible_mask,
)


def _entry_errors(scene, world, out, k0, to_m):
    """Error at the entries of the first two fittings after the kidnap's destination (None where
    the run ends before)."""
    err = np.abs(out["est"] - out["s_map"])
    ahead = [e for e in world.route.ct if e.s_m > to_m + 0.2][:2]
    found = []
    for e in ahead:
        idx = np.flatnonzero(out["s_true"][k0:] >= e.s_m)
        found.append(float(err[k0 + int(idx[0])]) if idx.size else None)
    return found + [None] * (2 - len(found))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep-particles", type=int, default=1000,
                    help="particles in the kidnap sweep (the rest: 1000, as the tests)")
    args = ap.parse_args()
    scene = Scene(_plan())
    res = {}
    maxerr, wrong, windows = [], 0, 0
    for ws in range(6):
        world, tt = scene.world(ws)
        for seed in range(4):
            o = drive(scene, world, tt, seed=100 + 4 * ws + seed)
            err = np.abs(o["est"] - o["s_map"])
            vis = visible_mask(world, tt, o["s_true"])
            maxerr.append(float(err[vis].max()))
            for j, (lo, hi) in enumerate(o["windows"]):
                sure = o["prob"][:, j] >= scene.mission.filter.switch_probability
                near = (o["s_map"] >= lo - TOL_M) & (o["s_map"] <= hi + TOL_M)
                wrong += bool(np.any(sure & ~near))
                windows += 1
    res["in_reach"] = {"runs": len(maxerr), "max_error_m": round(max(maxerr), 4),
                       "median_of_run_maxima_m": round(float(np.median(maxerr)), 4),
                       "windows_signalled_away": wrong, "windows": windows}

    travel, second = [], []
    for i in range(8):
        world, tt = scene.world(10 + i)
        o = drive(scene, world, tt, seed=200 + i, init="global", track_windows=False)
        err = np.abs(o["est"] - o["s_map"])
        bad = np.flatnonzero(visible_mask(world, tt, o["s_true"]) & (err >= TOL_M))
        k = min(int(bad[-1]) + 1 if bad.size else 0, err.size - 1)
        travel.append(round(float(o["s_true"][k]), 2))
        second.append(round(float(world.route.ct[1].s_m), 2))  # (the truth's, as the travel)
    res["global"] = {"runs": len(travel), "converged_after_m": travel,
                     "second_fitting_entry_m": second,
                     "before_second_fitting": sum(a < b for a, b in zip(travel, second, strict=True))}

    kid = []
    for i, (k0, to_m) in enumerate([(2000, 3.0), (1300, 14.0), (900, 12.0), (2500, 1.0)] * 4):
        world, tt = scene.world(20 + i // 4)
        o = drive(scene, world, tt, seed=300 + i, kidnap=(k0, to_m), track_windows=False)
        kid.append(round(_entry_errors(scene, world, o, k0, to_m)[0], 4))
    res["kidnap"] = {"runs": len(kid), "recovered_at_next_entry": sum(e < TOL_M for e in kid),
                     "error_at_next_entry_m": kid}

    sweep = {}
    route, table = scene.plan.route, scene.table
    no_echo = table.range_m[0] >= table.max_range_m[0] - 1e-9
    for to_m in (0.5, 1.0, 1.5, 2.0, 7.0, 7.5, 8.0, 12.5, 13.0, 13.5):
        entry = next(e.s_m for e in route.ct if e.s_m > to_m + 0.2)
        echo_from = float(table.s_m[np.flatnonzero((table.s_m >= to_m) & ~no_echo)[0]])
        for k0 in (1000, 2500):
            for w in range(4):
                world, tt = scene.world(40 + w)
                o = drive(scene, world, tt, seed=500 + w + 10 * k0, kidnap=(k0, to_m),
                          track_windows=False, n=args.sweep_particles)
                if abs(o["s_true"][k0 - 1] - to_m) < 1.0:
                    continue  # not a kidnap
                first, second = _entry_errors(scene, world, o, k0, to_m)
                if first is None:
                    continue
                row = sweep.setdefault(str(to_m), {
                    "next_entry_ahead_m": round(entry - to_m, 2),  # (on the map)
                    "coast_to_echo_onset_m": round(max(echo_from - to_m, 0.0), 2),
                    "runs": 0, "next": 0, "second_reached": 0, "second": 0})
                row["runs"] += 1
                row["next"] += first < TOL_M
                if second is not None:
                    row["second_reached"] += 1
                    row["second"] += second < TOL_M
    res["kidnap_sweep"] = {"particles": args.sweep_particles, **sweep}

    ok, errors = switch_runs()
    e = np.asarray(errors)
    res["switch_200"] = {"runs_all_within_5cm": int(ok), "runs": 200, "switches": int(e.size),
                         "mean_mm": round(1e3 * float(e.mean()), 1),
                         "std_mm": round(1e3 * float(e.std()), 1),
                         "min_mm": round(1e3 * float(e.min()), 1),
                         "max_mm": round(1e3 * float(e.max()), 1)}
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()

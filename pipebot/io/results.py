"""Writing simulation results: the run folder, summary.json, the time series as Parquet.

A run folder holds ``summary.json`` (DESIGN section 8), ``timeseries.parquet`` (one row per record
tick, SI units in the column names), ``events.json`` and ``mission.yaml`` (the exact text that was run,
so the run can be reproduced with the seed and version in the summary). Nothing is overwritten without
``force``; a non-finite number is never written silently (it is an error naming the column).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import shutil
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from pipebot.errors import PipebotError


def mission_hash(text: str) -> str:
    """SHA-256 of the mission file's text (what was run, byte for byte)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def default_run_dir(mission_name: str, now: _dt.datetime | None = None) -> Path:
    """``runs/<mission>-<UTC time>/``."""
    now = now or _dt.datetime.now(_dt.timezone.utc)
    return Path("runs") / f"{mission_name}-{now.strftime('%Y%m%dT%H%M%SZ')}"


def prepare_run_dir(path: Path, force: bool) -> Path:
    """Create the run folder; refuse an existing non-empty one unless ``force``."""
    if path.exists():
        if not path.is_dir():
            raise PipebotError(f"{path} exists and is not a folder")
        if any(path.iterdir()) and not force:
            raise PipebotError(f"{path} exists and is not empty; pass --force to overwrite it")
        if force:
            for child in path.iterdir():
                if child.name in _RUN_FILES:
                    if child.is_dir():
                        shutil.rmtree(child)
                    else:
                        child.unlink()
    path.mkdir(parents=True, exist_ok=True)
    return path


_RUN_FILES = {"summary.json", "timeseries.parquet", "events.json", "mission.yaml", "particles.npz",
              "recording.rrd", "runs", "aggregate.json"}


def check_finite_summary(summary: Mapping) -> None:
    """Raise if any number in the summary is NaN or infinite (never written silently)."""
    def walk(obj, path):
        if isinstance(obj, float) and not math.isfinite(obj):
            raise PipebotError(f"summary field {path} is not finite ({obj}); refusing to write it")
        if isinstance(obj, Mapping):
            for k, v in obj.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(obj, list | tuple):
            for i, v in enumerate(obj):
                walk(v, f"{path}[{i}]")

    walk(summary, "")


def write_summary(path: Path, summary: Mapping) -> None:
    check_finite_summary(summary)
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def write_timeseries(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write equal-length columns to Parquet; non-finite floats are an error naming the column.

    Columns that are legitimately undefined at some ticks (e.g. a range with no reading) must use a
    sentinel documented in the column's name or be masked by the producer before writing.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    lengths = {k: len(v) for k, v in columns.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"time series columns differ in length: {lengths}")
    arrays = {}
    for name, values in columns.items():
        arr = np.asarray(values)
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise PipebotError(f"time series column '{name}' is not finite at row {bad}; refusing to write it")
        arrays[name] = pa.array(arr)
    table = pa.table(arrays)
    pq.write_table(table, path, compression="zstd")


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}


def write_run(run_dir: Path, result, mission_text: str) -> None:
    """Write a run folder: summary.json, timeseries.parquet, events.json, mission.yaml."""
    run_dir = Path(run_dir)
    (run_dir / "mission.yaml").write_text(mission_text, encoding="utf-8")
    write_timeseries(run_dir / "timeseries.parquet", result.columns)
    (run_dir / "events.json").write_text(
        json.dumps([e.as_dict() for e in result.events], indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )
    if len(result.particles_t_s):
        np.savez_compressed(run_dir / "particles.npz", particles_t_s=result.particles_t_s,
                            particles_s_m=result.particles_s_m)
    write_summary(run_dir / "summary.json", result.summary)

"""What ``pipebot report`` shows, as data: read a run or a campaign folder, check it, compute the
series and tables the report's figures plot (docs/report.md). No matplotlib here.

:func:`load_report_data` looks at a folder and returns one of

- :class:`RunData` (a run folder of ``pipebot simulate MISSION --out DIR``: ``summary.json``, and
  what else is there of ``timeseries.parquet``, ``events.json``, ``mission.yaml``);
- :class:`CampaignData` (``pipebot simulate MISSION --runs N --out DIR``: ``aggregate.json``,
  ``mission.yaml``, ``runs/seed-NNNNNN/summary.json``);
- :class:`SuiteData` (a folder of campaign folders, e.g. a route suite).

Every figure's data is a frozen dataclass of numpy arrays taken from, or computed from, the run's
columns and summaries; the figures (:mod:`pipebot.viz.report`) only draw them. What a folder lacks
leaves out what needs it, with a note; what makes the folder unreadable (no summary, a truncated
Parquet file, a summary from an incompatible pipebot version) is a :class:`PipebotError`.

This is the only module of the report that imports pipebot internals, and only
``pipebot.io.mission_file`` (load and plan the saved mission), ``pipebot.io.campaign``
(``wilson_interval``, ``percentile_summary``), ``pipebot.core.robot.commands.vva_speed_ratios`` and
``pipebot.errors``. The time series is read with pyarrow directly (:func:`read_columns`).
"""

from __future__ import annotations

import json
import math
import re
import shlex
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipebot.errors import PipebotError

#: the attitude band of the paper's Fig. 3 and of ``stabilization_settling_time_s`` [deg]
ATTITUDE_BAND_DEG = 2.0
#: at most this many per-fitting wheel-speed panels (the paper's Fig. 5)
MAX_FITTING_PANELS = 12
#: worst runs listed in a campaign report
MAX_WORST_RUNS = 10
#: the stop's tolerance (a run reaches its goal within 1 in of the stand-off) [m]
STOP_TOLERANCE_M = 0.0254
INCH_M = 0.0254
PHASE_NAMES = {1: "track", 2: "configuration", 3: "stop"}
RUN_FILES = ("summary.json", "timeseries.parquet", "events.json", "mission.yaml", "particles.npz")

_SEED_DIR = re.compile(r"^seed-(\d+)$")
_VERSION = re.compile(r"^(\d+)\.(\d+)")


# ------------------------------------------------------------------------------------ helpers


def current_version() -> str:
    """The running pipebot's version."""
    import pipebot

    return str(pipebot.__version__)


def versions_compatible(run_version: str, this_version: str) -> bool:
    """Whether a report of this pipebot can read a folder written by ``run_version``.

    Semantic versioning: the same major version, and below 1.0 the same minor version too (a 0.x
    minor release may change the files).
    """
    a, b = _VERSION.match(str(run_version)), _VERSION.match(str(this_version))
    if a is None or b is None:
        return False
    if a.group(1) != b.group(1):
        return False
    return a.group(1) != "0" or a.group(2) == b.group(2)


def _check_version(summary: Mapping, where: Path) -> str:
    version = summary.get("pipebot_version")
    if not isinstance(version, str) or not version:
        raise PipebotError(f"{where} has no pipebot_version: not a summary written by pipebot simulate")
    this = current_version()
    if not versions_compatible(version, this):
        raise PipebotError(f"{where} was written by pipebot {version}, which this pipebot ({this}) cannot "
                           f"report on (incompatible version); simulate the mission again with pipebot {this}")
    return version


def _read_json(path: Path, what: str):
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PipebotError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise PipebotError(f"{path} is not UTF-8 text: not {what}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise PipebotError(f"{path} is not valid JSON ({exc.msg} at line {exc.lineno}): "
                           f"truncated or not {what}") from None


def read_summary(path: Path) -> dict:
    """A run's ``summary.json``: a JSON object with ``success`` and a compatible ``pipebot_version``."""
    data = _read_json(path, "a run summary")
    if not isinstance(data, dict):
        raise PipebotError(f"{path} is not a run summary (a JSON object expected, got {type(data).__name__})")
    if not isinstance(data.get("success"), bool):
        raise PipebotError(f"{path} is not a run summary: no boolean 'success'")
    _check_version(data, path)
    return data


def num(summary: Mapping, key: str) -> float | None:
    """``summary[key]`` as a float, None when absent or null; a PipebotError for a non-number."""
    v = summary.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise PipebotError(f"summary field {key} must be a number or null, got {v!r}")
    v = float(v)
    return v if math.isfinite(v) else None


def _int(summary: Mapping, key: str, default: int = 0) -> int:
    v = num(summary, key)
    return default if v is None else int(v)


def switch_errors(summary: Mapping) -> list[float | None]:
    """``switch_errors_m`` as floats (None: phase 2 never began at that configuration)."""
    raw = summary.get("switch_errors_m") or []
    if not isinstance(raw, list):
        raise PipebotError(f"summary field switch_errors_m must be a list, got {raw!r}")
    out: list[float | None] = []
    for i, v in enumerate(raw):
        if v is None:
            out.append(None)
        elif isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
        else:
            raise PipebotError(f"summary field switch_errors_m[{i}] must be a number or null, got {v!r}")
    return out


def _g(v: float | None, unit: str = "", digits: int = 3) -> str:
    """A number with ``digits`` significant digits and its unit; an en dash for None."""
    if v is None:
        return "–"
    text = f"{v:.0f}" if abs(v) >= 10**digits else f"{v:.{digits}g}"
    return f"{text} {unit}".strip()


def _mm(v_m: float | None, signed: bool = False) -> str:
    """A length in mm below 1 m, in m above (``+2.3 mm``, ``-3.20 m``)."""
    if v_m is None:
        return "–"
    sign = "+" if signed else ""
    if abs(v_m) >= 1.0:
        return f"{v_m:{sign}.2f} m"
    return f"{v_m * 1e3:{sign}.1f} mm"


def outcome_of(summary: Mapping) -> tuple[str, str]:
    """("SUCCESS" | "FAILED" | "INTERRUPTED", reason text) of a run's summary."""
    if summary.get("success"):
        return "SUCCESS", ""
    failure = summary.get("failure") or ("goal not reached" if not summary.get("reached_goal") else "unknown")
    if failure == "interrupted":
        return "INTERRUPTED", "the run was stopped before its end"
    detail = summary.get("failure_detail")
    return "FAILED", f"{failure}: {detail}" if detail else str(failure)


# ------------------------------------------------------------------------------------- route


@dataclass(frozen=True)
class Fitting:
    """One CT entry of the map: where it is and what the robot must do there."""

    index: int
    type: str
    action: str
    angle_deg: float
    direction: str | None
    s_m: float
    length_m: float
    radius_m: float | None
    diameter_m: float
    xyz_m: tuple[float, float, float]  # middle of the fitting on the map's centreline

    @property
    def label(self) -> str:
        """``CT3 bend turn_left 90°``."""
        text = f"CT{self.index} {self.type} {self.action}"
        if self.angle_deg:
            text += f" {round(self.angle_deg, 1):g}°"
        return text

    @property
    def turning(self) -> bool:
        return self.action.startswith("turn") and self.radius_m is not None and self.direction is not None


@dataclass(frozen=True)
class RouteData:
    """The map route planned again from the saved ``mission.yaml``.

    ``s_m`` (N,) samples the route's arc length (denser in fittings), ``xyz_m`` (N, 3) the
    centreline there. ``standoff_m`` is the stop's stand-off before the end, ``front_offset_m``
    the robot's reference point to its front.
    """

    length_m: float
    s_m: np.ndarray
    xyz_m: np.ndarray
    fittings: tuple[Fitting, ...]
    standoff_m: float | None
    front_offset_m: float | None
    mission_name: str

    @property
    def configurations(self) -> tuple[Fitting, ...]:
        """The CT entries that are not the end."""
        return tuple(f for f in self.fittings if f.type != "end")


def load_route(mission_path: Path) -> RouteData:
    """Plan the saved mission (its map route and CT array). A bad mission is a MissionError."""
    from pipebot.io.mission_file import load_mission_text, plan_loaded

    try:
        text = mission_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PipebotError(f"cannot read {mission_path}: {exc}") from None
    plan = plan_loaded(load_mission_text(text, str(mission_path)))
    route = plan.route
    length = float(route.length_m)
    n = int(min(4000, max(400, length / 0.25)))
    parts = [np.linspace(0.0, length, n)]
    for e in route.ct:
        if e.length_m and e.length_m > 0:
            parts.append(np.linspace(e.s_m, min(e.s_m + e.length_m, length), 40))
    s = np.unique(np.clip(np.concatenate(parts), 0.0, length))
    xyz = np.asarray(route.position(s), dtype=float).reshape(-1, 3)
    fittings = []
    for e in route.ct:
        mid = min(float(e.s_m) + 0.5 * float(e.length_m or 0.0), length)
        p = np.asarray(route.position(np.array([mid])), dtype=float).reshape(-1, 3)[0]
        fittings.append(Fitting(int(e.index), str(getattr(e.type, "value", e.type)),
                                str(getattr(e.action, "value", e.action)), float(e.angle_deg or 0.0),
                                e.direction, float(e.s_m), float(e.length_m or 0.0),
                                None if e.radius_m is None else float(e.radius_m), float(e.diameter_m),
                                (float(p[0]), float(p[1]), float(p[2]))))
    mission = plan.mission
    standoff = getattr(getattr(mission, "controller", None), "standoff_m", None)
    front = getattr(getattr(mission, "robot", None), "front_offset_m", None)
    return RouteData(length, s, xyz, tuple(fittings), None if standoff is None else float(standoff),
                     None if front is None else float(front), str(mission.name))


def _try_route(folder: Path, notes: list[str]) -> RouteData | None:
    path = folder / "mission.yaml"
    if not path.is_file():
        notes.append("no mission.yaml: no route, fittings or VVA ratios (the robot's recorded track is drawn)")
        return None
    try:
        return load_route(path)
    except PipebotError as exc:
        first = str(exc).splitlines()[0]
        notes.append(f"mission.yaml cannot be planned by this pipebot ({first}): the route is left out")
        return None


# ----------------------------------------------------------------------------- run: figures


@dataclass(frozen=True)
class PlanView:
    """Plan view (x, y) of the route, the robot's track and the elevation profile.

    ``route_*`` from the map route (None without mission.yaml), ``track_*`` the recorded robot centre
    (truth). ``failure_xy_m`` is where the robot was when the run failed.
    """

    route_s_m: np.ndarray | None
    route_xyz_m: np.ndarray | None
    track_s_m: np.ndarray | None
    track_xyz_m: np.ndarray | None
    fittings: tuple[Fitting, ...]
    start_xy_m: tuple[float, float] | None
    goal_xy_m: tuple[float, float] | None
    failure_xy_m: tuple[float, float] | None
    failure_label: str | None
    level: bool  # no elevation change worth a panel (< 1 cm)


@dataclass(frozen=True)
class Stabilization:
    """The paper's Fig. 3: speed, phi and psi over the first seconds, the 2° band, the settling time."""

    t_s: np.ndarray
    v_m_per_s: np.ndarray
    v_target_m_per_s: np.ndarray
    phi_deg: np.ndarray
    psi_deg: np.ndarray
    band_deg: float
    settling_time_s: float | None
    window_s: float


@dataclass(frozen=True)
class Motion:
    """Commanded and measured speed and the attitude over the whole run, phase-2 intervals."""

    t_s: np.ndarray
    v_m_per_s: np.ndarray
    v_target_m_per_s: np.ndarray
    phi_deg: np.ndarray | None
    psi_deg: np.ndarray | None
    config_intervals_s: tuple[tuple[float, float, int], ...]  # (t start, t end, CT index) in phase 2
    failure_t_s: float | None
    stop_intervals_s: tuple[tuple[float, float], ...] = ()  # phase 3


@dataclass(frozen=True)
class FittingPanel:
    """The paper's Fig. 5 for one fitting: measured wheel-speed ratios against the VVA ratios.

    ``ratio`` (N, 3) is ``omega_i / mean(omega)`` (NaN while the wheels barely turn), ``t_s``
    relative to the fitting's entry; ``vva`` (3,) the VVA ratios of the map's entry (all 1 for a
    fitting passed without a turn); ``phase2_s`` the phase-2 interval (relative), if any.
    """

    fitting: Fitting
    t_s: np.ndarray
    ratio: np.ndarray
    vva: np.ndarray
    phase2_s: tuple[float, float] | None
    inside_s: tuple[float, float]  # while the robot's centre is inside the fitting (relative)


@dataclass(frozen=True)
class Localization:
    """Estimate minus truth (map arc length) against arc length, the 2-sigma band, the phase strip."""

    s_m: np.ndarray
    error_m: np.ndarray
    two_sigma_m: np.ndarray
    phase: np.ndarray
    fittings: tuple[Fitting, ...]
    worst_s_m: float
    worst_error_m: float


@dataclass(frozen=True)
class Ranging:
    """The first ranger's reading and the noise-free expected range against time."""

    t_s: np.ndarray
    range_m: np.ndarray
    expected_m: np.ndarray


@dataclass(frozen=True)
class Energy:
    """Energy drawn against the distance along the route."""

    s_m: np.ndarray
    energy_wh: np.ndarray
    wh_per_km: float | None


@dataclass(frozen=True)
class StopApproach:
    """The paper's Fig. 9: the robot's front to the end cap against time, the stand-off line."""

    t_s: np.ndarray
    distance_m: np.ndarray
    standoff_m: float | None
    tolerance_m: float
    final_m: float | None


@dataclass(frozen=True)
class Header:
    """The report's first screen: outcome, facts, where it struggled, the summary table."""

    kind: str  # "run", "campaign", "suite"
    title: str
    outcome: str  # SUCCESS, FAILED, INTERRUPTED, or a campaign's "98 / 100 succeeded"
    outcome_detail: str
    facts: tuple[tuple[str, str], ...]
    struggles: tuple[str, ...]
    table: tuple[tuple[str, str], ...]
    reproduce: str | None = None


@dataclass(frozen=True)
class RunData:
    """Everything a run report shows (each figure's data is None when the folder lacks it)."""

    folder: Path
    summary: dict
    columns: dict[str, np.ndarray] | None
    events: tuple[dict, ...]
    route: RouteData | None
    header: Header
    plan: PlanView | None
    stabilization: Stabilization | None
    motion: Motion | None
    fitting_panels: tuple[FittingPanel, ...]
    fittings_reached: int
    localization: Localization | None
    ranging: Ranging | None
    energy: Energy | None
    stop: StopApproach | None
    notes: tuple[str, ...] = field(default_factory=tuple)


def _column_values(chunked) -> np.ndarray | None:
    """A numeric Arrow column as a numpy array (None for other types).

    Primitive columns without nulls are read straight from their buffers: pyarrow's own
    ``to_numpy`` imports pandas (0.6 s); anything else goes through it.
    """
    import pyarrow as pa

    typ = chunked.type
    if not (pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ)):
        return None
    if pa.types.is_boolean(typ) or chunked.null_count:
        return np.asarray(chunked.to_numpy())
    dtype = np.dtype(typ.to_pandas_dtype())
    parts = [np.frombuffer(c.buffers()[1], dtype=dtype)[c.offset:c.offset + len(c)] for c in chunked.chunks]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)


def read_columns(path: Path) -> dict[str, np.ndarray]:
    """The run's numeric time-series columns; a truncated or corrupt file is a PipebotError.

    The same arrays as ``pipebot.io.results.read_timeseries``, read with ``pyarrow.parquet.ParquetFile``
    and from the column buffers, so that neither pyarrow.dataset nor pandas is imported (0.8 s of a
    report's time).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.ParquetFile(path).read()
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise PipebotError(f"{path} is not a readable Parquet file (truncated or corrupt?): {exc}") from None
    out = {}
    for name in table.column_names:
        values = _column_values(table.column(name))
        if values is not None:
            out[name] = values
    return out


def read_events(path: Path) -> tuple[dict, ...]:
    """``events.json``: a list of {t_s, kind, message, ct_index}."""
    raw = _read_json(path, "a list of events")
    if not isinstance(raw, list):
        raise PipebotError(f"{path} is not a list of events")
    out = []
    for i, e in enumerate(raw):
        try:
            out.append({"t_s": float(e["t_s"]), "kind": str(e["kind"]), "message": str(e.get("message", "")),
                        "ct_index": int(e.get("ct_index", -1))})
        except (KeyError, TypeError, ValueError):
            raise PipebotError(f"{path}: event {i} lacks t_s or kind ({e!r})") from None
    return tuple(out)


def _has(columns: Mapping | None, *names: str) -> bool:
    return columns is not None and all(n in columns for n in names)


def _f(columns: Mapping, name: str) -> np.ndarray:
    return np.asarray(columns[name], dtype=float)


def _failure_time(summary: Mapping, events: Sequence[Mapping], columns: Mapping | None) -> float | None:
    if summary.get("success") or not summary.get("failure"):
        return None
    for e in events:
        if e["kind"] == "failure":
            return e["t_s"]
    if _has(columns, "t_s") and len(columns["t_s"]):
        return float(columns["t_s"][-1])
    return None


def _row_at(t: np.ndarray, t_s: float) -> int:
    return int(min(max(np.searchsorted(t, t_s, side="right") - 1, 0), t.size - 1))


def _fitting_at(route: RouteData | None, s_m: float) -> Fitting | None:
    """The fitting whose span holds ``s_m``, else the nearest one within 1 m (map arc length)."""
    if route is None or not route.fittings:
        return None
    for f in route.fittings:
        if f.s_m - 1e-9 <= s_m <= f.s_m + f.length_m + 1e-9:
            return f
    best = min(route.fittings, key=lambda f: min(abs(s_m - f.s_m), abs(s_m - f.s_m - f.length_m)))
    gap = min(abs(s_m - best.s_m), abs(s_m - best.s_m - best.length_m))
    return best if gap <= 1.0 else None


def plan_view(route: RouteData | None, columns: Mapping | None, summary: Mapping,
              failure_t_s: float | None) -> PlanView | None:
    track_s = track = None
    if _has(columns, "x_m", "y_m", "z_m") and len(columns["x_m"]):
        track = np.stack([_f(columns, "x_m"), _f(columns, "y_m"), _f(columns, "z_m")], axis=1)
        track_s = _f(columns, "s_true_m") if "s_true_m" in columns else None
    if route is None and track is None:
        return None
    start = goal = fail_xy = None
    label = None
    if route is not None:
        start = (float(route.xyz_m[0, 0]), float(route.xyz_m[0, 1]))
        goal = (float(route.xyz_m[-1, 0]), float(route.xyz_m[-1, 1]))
    elif track is not None:
        start = (float(track[0, 0]), float(track[0, 1]))
    if failure_t_s is not None and track is not None and _has(columns, "t_s"):
        i = _row_at(_f(columns, "t_s"), failure_t_s)
        fail_xy = (float(track[i, 0]), float(track[i, 1]))
        label = str(summary.get("failure"))
    z = route.xyz_m[:, 2] if route is not None else track[:, 2]
    level = bool(np.ptp(z) < 0.01) if z.size else True
    return PlanView(None if route is None else route.s_m, None if route is None else route.xyz_m, track_s, track,
                    () if route is None else route.fittings, start, goal, fail_xy, label, level)


def stabilization(columns: Mapping | None, summary: Mapping) -> Stabilization | None:
    if not _has(columns, "t_s", "phi_rad", "psi_rad") or not len(columns["t_s"]):
        return None
    t = _f(columns, "t_s")
    settle = num(summary, "stabilization_settling_time_s")
    window = max(6.0, 3.0 * (settle or 0.0))
    m = t <= t[0] + window
    if "phase" in columns:  # phase 2 turns the robot on purpose: stop the window there
        later = np.flatnonzero(np.asarray(columns["phase"]) != 1)
        if later.size and later[0] > 2:
            m &= np.arange(t.size) < later[0]
    v = _f(columns, "v_m_per_s")[m] if "v_m_per_s" in columns else np.full(int(m.sum()), np.nan)
    vt = _f(columns, "v_target_m_per_s")[m] if "v_target_m_per_s" in columns else np.full(int(m.sum()), np.nan)
    return Stabilization(t[m], v, vt, np.degrees(_f(columns, "phi_rad")[m]), np.degrees(_f(columns, "psi_rad")[m]),
                         ATTITUDE_BAND_DEG, settle, window)


def _intervals(t: np.ndarray, mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) row of each run of True in ``mask``."""
    if not mask.any():
        return []
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def motion(columns: Mapping | None, failure_t_s: float | None) -> Motion | None:
    if not _has(columns, "t_s", "v_m_per_s", "v_target_m_per_s") or not len(columns["t_s"]):
        return None
    t = _f(columns, "t_s")
    intervals, stops = [], []
    if _has(columns, "phase", "ct_index"):
        phase, ct = np.asarray(columns["phase"]), np.asarray(columns["ct_index"])
        for a, b in _intervals(t, phase == 2):
            intervals.append((float(t[a]), float(t[min(b + 1, t.size - 1)]), int(ct[a])))
        for a, b in _intervals(t, phase == 3):
            stops.append((float(t[a]), float(t[b])))
    phi = np.degrees(_f(columns, "phi_rad")) if "phi_rad" in columns else None
    psi = np.degrees(_f(columns, "psi_rad")) if "psi_rad" in columns else None
    return Motion(t, _f(columns, "v_m_per_s"), _f(columns, "v_target_m_per_s"), phi, psi, tuple(intervals),
                  failure_t_s, tuple(stops))


def vva_ratios(f: Fitting) -> np.ndarray:
    """VVA wheel-speed ratios of a CT entry (pipebot.core.robot.commands.vva_speed_ratios); ones without a turn."""
    if not f.turning:
        return np.ones(3)
    from pipebot.core.robot.commands import vva_speed_ratios

    return np.asarray(vva_speed_ratios(f.radius_m, f.diameter_m, f.direction), dtype=float)


WHEELS = ("wheel_speed_1_rad_per_s", "wheel_speed_2_rad_per_s", "wheel_speed_3_rad_per_s")


def wheel_ratios(columns: Mapping) -> np.ndarray:
    """``omega_i / mean(omega_1..3)`` (N, 3); NaN where the mean is below 5 % of its largest value."""
    w = np.stack([_f(columns, n) for n in WHEELS], axis=1)
    mean = w.mean(axis=1)
    top = float(np.max(np.abs(mean))) if mean.size else 0.0
    ok = np.abs(mean) > 0.05 * top if top > 0 else np.zeros(mean.shape, dtype=bool)
    out = np.full(w.shape, np.nan)
    out[ok] = w[ok] / mean[ok, None]
    return out


def fitting_panels(route: RouteData | None, columns: Mapping | None) -> tuple[tuple[FittingPanel, ...], int]:
    """One panel per configuration the robot entered (the first MAX_FITTING_PANELS), and how many it entered."""
    need = ("t_s", "s_true_map_m", *WHEELS)
    if route is None or not _has(columns, *need) or not len(columns["t_s"]):
        return (), 0
    t = _f(columns, "t_s")
    s = np.maximum.accumulate(_f(columns, "s_true_map_m"))
    ratio = wheel_ratios(columns)
    phase = np.asarray(columns["phase"]) if "phase" in columns else None
    ct = np.asarray(columns["ct_index"]) if "ct_index" in columns else None
    panels, entered = [], 0
    for f in route.configurations:
        i_in = int(np.searchsorted(s, f.s_m, side="left"))
        if i_in >= t.size:
            continue
        entered += 1
        if len(panels) >= MAX_FITTING_PANELS:
            continue
        i_out = min(int(np.searchsorted(s, f.s_m + f.length_m, side="left")), t.size - 1)
        t_in, t_out = float(t[i_in]), float(t[i_out])
        p2 = None
        if phase is not None and ct is not None:
            rows = np.flatnonzero((phase == 2) & (ct == f.index))
            if rows.size:
                p2 = (float(t[rows[0]]) - t_in, float(t[min(rows[-1] + 1, t.size - 1)]) - t_in)
        lo = min(t_in, t_in + (p2[0] if p2 else 0.0))
        hi = max(t_out, t_in + (p2[1] if p2 else 0.0))
        pad = max(1.0, 0.5 * (hi - lo))
        m = (t >= lo - pad) & (t <= hi + pad)
        panels.append(FittingPanel(f, t[m] - t_in, ratio[m], vva_ratios(f), p2, (0.0, t_out - t_in)))
    return tuple(panels), entered


def localization(route: RouteData | None, columns: Mapping | None) -> Localization | None:
    if not _has(columns, "s_true_map_m", "s_est_m", "s_std_m") or not len(columns["s_est_m"]):
        return None
    s = _f(columns, "s_true_map_m")
    err = _f(columns, "s_est_m") - s
    phase = np.asarray(columns["phase"]) if "phase" in columns else np.ones(s.size, dtype=int)
    k = int(np.argmax(np.abs(err)))
    return Localization(s, err, 2.0 * _f(columns, "s_std_m"), phase, () if route is None else route.fittings,
                        float(s[k]), float(err[k]))


def ranging(columns: Mapping | None) -> Ranging | None:
    if not _has(columns, "t_s", "range_m", "range_expected_m") or not len(columns["t_s"]):
        return None
    return Ranging(_f(columns, "t_s"), _f(columns, "range_m"), _f(columns, "range_expected_m"))


def energy(columns: Mapping | None) -> Energy | None:
    if not _has(columns, "s_true_m", "energy_wh") or not len(columns["s_true_m"]):
        return None
    s, e = _f(columns, "s_true_m"), _f(columns, "energy_wh")
    dist = float(s[-1] - s[0])
    return Energy(s, e, float(e[-1] - e[0]) / (dist / 1000.0) if dist > 0 else None)


def stop_approach(route: RouteData | None, columns: Mapping | None, summary: Mapping) -> StopApproach | None:
    """The front-to-end distance over the final approach (within 2 m or 4 stand-offs of the end)."""
    if not _has(columns, "t_s", "s_true_m") or not len(columns["t_s"]):
        return None
    length = num(summary, "truth_route_length_m") or num(summary, "route_length_m")
    if length is None and route is not None:
        length = route.length_m
    if length is None:
        return None
    front = route.front_offset_m if route is not None and route.front_offset_m is not None else 0.0
    standoff = route.standoff_m if route is not None else None
    d = length - (_f(columns, "s_true_m") + front)
    window = max(2.0, 4.0 * (standoff or 0.0))
    near = np.flatnonzero(d <= window)
    if near.size == 0:
        return None
    i0 = max(int(near[0]) - 1, 0)
    t = _f(columns, "t_s")
    return StopApproach(t[i0:], d[i0:], standoff, STOP_TOLERANCE_M, num(summary, "final_distance_to_end_m"))


# ------------------------------------------------------------------------------- run: header

_KNOWN_RUN_KEYS = {
    "mission", "success", "reached_goal", "failure", "failure_detail", "sim_time_s", "wall_time_s",
    "realtime_factor", "configurations_total", "configurations_passed", "wrong_turns",
    "final_distance_to_end_m", "localization_rmse_m", "localization_max_error_m", "switch_errors_m",
    "stabilization_settling_time_s", "max_abs_phi_deg", "max_abs_psi_deg", "velocity_tracking_rmse_m_per_s",
    "energy_wh", "route_length_m", "truth_route_length_m", "n_particles", "localization", "seed",
    "pipebot_version", "mission_sha256", "configurations", "final_estimate_std_m", "disturbances",
}


def _short(value, limit: int = 60) -> str:
    text = json.dumps(value, ensure_ascii=False) if not isinstance(value, str) else value
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _ct_label(route: RouteData | None, index: int) -> str:
    if route is not None:
        for f in route.fittings:
            if f.index == index:
                return f.label
    return f"CT{index}"


def reproduce_command(mission_path: Path, seed, n_particles=None, out: str | None = None) -> str:
    """``pipebot simulate MISSION --seed N [--particles P] --out DIR``: one run, again."""
    cmd = ["pipebot", "simulate", str(mission_path), "--seed", str(seed)]
    if isinstance(n_particles, int) and not isinstance(n_particles, bool) and n_particles > 0:
        cmd += ["--particles", str(n_particles)]
    if out:
        cmd += ["--out", out]
    return " ".join(shlex.quote(c) for c in cmd)


#: event kinds that are routine (not listed among the struggles)
ROUTINE_EVENTS = {"phase", "configuration_passed", "goal", "failure"}


def run_struggles(summary: Mapping, route: RouteData | None, loc: Localization | None,
                  failure_where: str | None, events: Sequence[Mapping] = ()) -> list[str]:
    """Short lines that say where the run struggled, worst first."""
    out = []
    outcome, reason = outcome_of(summary)
    if outcome != "SUCCESS":
        out.append(f"{outcome.lower()}: {reason}" + (f", {failure_where}" if failure_where else ""))
    unusual = [e for e in events if e["kind"] not in ROUTINE_EVENTS]
    for e in unusual[:3]:
        out.append(f"{e['kind']} at t = {e['t_s']:.1f} s: {e['message']}")
    if len(unusual) > 3:
        out.append(f"{len(unusual) - 3} more such events (see Events)")
    wrong = _int(summary, "wrong_turns")
    if wrong:
        out.append(f"{wrong} wrong turn{'s' if wrong != 1 else ''}")
    total, passed = _int(summary, "configurations_total"), _int(summary, "configurations_passed")
    if total and passed < total:
        out.append(f"passed {passed} of {total} configurations; stopped before {_ct_label(route, passed)}")
    errs = [(i, e) for i, e in enumerate(switch_errors(summary)) if e is not None]
    if errs:
        i, e = max(errs, key=lambda ie: abs(ie[1]))
        out.append(f"largest switch error {_mm(e, signed=True)} at {_ct_label(route, i)}")
    if loc is not None:
        near = _fitting_at(route, loc.worst_s_m)
        where = f" (near {near.label})" if near is not None else ""
        out.append(f"largest localization error {_mm(loc.worst_error_m, signed=True)} at s = {loc.worst_s_m:.2f} m"
                   f"{where}")
    settle = num(summary, "stabilization_settling_time_s")
    worst_deg = max(num(summary, "max_abs_phi_deg") or 0.0, num(summary, "max_abs_psi_deg") or 0.0)
    if settle is None and worst_deg > ATTITUDE_BAND_DEG and "stabilization_settling_time_s" in summary:
        out.append(f"attitude never settled within ±{ATTITUDE_BAND_DEG:g}° (max {worst_deg:.1f}°)")
    elif settle is not None and settle > 2.0:
        out.append(f"attitude settled within ±{ATTITUDE_BAND_DEG:g}° only after {settle:.2f} s (paper: < 2 s)")
    if not out:
        out.append("nothing stood out")
    return out


def run_table(summary: Mapping, route: RouteData | None) -> list[tuple[str, str]]:
    """The summary table: (quantity, value with unit), known fields first, then any others."""
    outcome, reason = outcome_of(summary)
    rows = [("outcome", outcome + (f" ({reason})" if reason else ""))]
    if "reached_goal" in summary:
        rows.append(("reached goal", "yes" if summary.get("reached_goal") else "no"))
    if "configurations_total" in summary:
        rows.append(("configurations passed",
                     f"{_int(summary, 'configurations_passed')} / {_int(summary, 'configurations_total')}"))
    if "wrong_turns" in summary:
        rows.append(("wrong turns", str(_int(summary, "wrong_turns"))))
    fd = num(summary, "final_distance_to_end_m")
    if "final_distance_to_end_m" in summary:
        rows.append(("final distance to end", "–" if fd is None else f"{fd:.3f} m ({fd / INCH_M:.1f} in)"))
    if "final_estimate_std_m" in summary:
        rows.append(("final belief spread (1σ)", _mm(num(summary, "final_estimate_std_m"))))
    rows.append(("localization RMSE", _mm(num(summary, "localization_rmse_m"))))
    rows.append(("localization max error", _mm(num(summary, "localization_max_error_m"))))
    errs = [(i, e) for i, e in enumerate(switch_errors(summary)) if e is not None]
    if errs:
        i, e = max(errs, key=lambda ie: abs(ie[1]))
        rows.append(("max |switch error|", f"{_mm(abs(e))} ({_ct_label(route, i)})"))
    rows.append(("settling time (±2°)", _g(num(summary, "stabilization_settling_time_s"), "s")))
    phi, psi = num(summary, "max_abs_phi_deg"), num(summary, "max_abs_psi_deg")
    rows.append(("max |φ|, |ψ|", f"{_g(phi)}°, {_g(psi)}°"))
    rows.append(("speed tracking RMSE", _g(num(summary, "velocity_tracking_rmse_m_per_s"), "m/s")))
    e_wh = num(summary, "energy_wh")
    rows.append(("energy", _g(e_wh, "Wh")))
    rows.append(("simulated time", _g(num(summary, "sim_time_s"), "s", 5)))
    if "wall_time_s" in summary:
        rows.append(("wall time", _g(num(summary, "wall_time_s"), "s")
                     + (f" ({_g(num(summary, 'realtime_factor'), '', 4)}× real time)"
                        if num(summary, "realtime_factor") else "")))
    length = num(summary, "truth_route_length_m") or num(summary, "route_length_m")
    rows.append(("route length", _g(length, "m", 5)))
    if "localization" in summary:
        n = summary.get("n_particles")
        rows.append(("localization", str(summary.get("localization"))
                     + (f" ({n} particles)" if isinstance(n, int) and n > 0 else "")))
    if "disturbances" in summary:
        rows.append(("world disturbances", "on (joints, traction, turbulence)" if summary["disturbances"] else "off"))
    rows.append(("seed", str(summary.get("seed", "–"))))
    rows.append(("pipebot version", str(summary.get("pipebot_version", "–"))))
    if summary.get("mission_sha256"):
        rows.append(("mission SHA-256", str(summary["mission_sha256"])[:16] + "…"))
    for key in sorted(set(summary) - _KNOWN_RUN_KEYS):  # fields of a newer pipebot: shown as they are
        rows.append((key, _short(summary[key])))
    return rows


def load_run(folder: Path) -> RunData:
    """Read and check a run folder and compute every figure's data."""
    folder = Path(folder)
    notes: list[str] = []
    summary = read_summary(folder / "summary.json")
    columns = None
    ts = folder / "timeseries.parquet"
    if ts.is_file():
        columns = read_columns(ts)
        if "t_s" not in columns:
            raise PipebotError(f"{ts} has no t_s column: not a pipebot time series")
        if not len(columns["t_s"]):
            notes.append("the time series has no rows: only the summary is shown")
    else:
        notes.append("no timeseries.parquet (an interrupted run?): only the summary and events are shown")
    events: tuple[dict, ...] = ()
    if (folder / "events.json").is_file():
        events = read_events(folder / "events.json")
    else:
        notes.append("no events.json: no events listed")
    route = _try_route(folder, notes)
    if columns is not None and len(columns.get("t_s", ())):
        missing = [c for c in ("s_true_m", "s_true_map_m", "s_est_m", "s_std_m", "x_m", "y_m", "z_m",
                               "v_m_per_s", "v_target_m_per_s", "phi_rad", "psi_rad", *WHEELS, "range_m",
                               "range_expected_m", "phase", "ct_index", "energy_wh") if c not in columns]
        if missing:
            notes.append(f"time-series columns missing: {', '.join(missing)} (figures that need them are left out)")
    fail_t = _failure_time(summary, events, columns)
    loc = localization(route, columns)
    panels, entered = fitting_panels(route, columns)
    if entered > len(panels):
        notes.append(f"wheel speeds shown for the first {len(panels)} of the {entered} fittings the robot entered")
    failure_where = None
    if fail_t is not None:
        failure_where = f"t = {fail_t:.1f} s"
        if _has(columns, "t_s", "s_true_map_m") and len(columns["t_s"]):
            s_fail = float(_f(columns, "s_true_map_m")[_row_at(_f(columns, "t_s"), fail_t)])
            near = _fitting_at(route, s_fail)
            failure_where = f"at s = {s_fail:.2f} m" + (f" ({near.label})" if near else "") + f", t = {fail_t:.1f} s"
    outcome, reason = outcome_of(summary)
    if outcome == "SUCCESS":
        total = _int(summary, "configurations_total")
        fd = num(summary, "final_distance_to_end_m")
        parts = ["reached the goal"]
        if total:
            parts.append(f"passed {_int(summary, 'configurations_passed')} of {total} configurations")
        if fd is not None:
            target = route.standoff_m if route is not None else None
            parts.append(f"stopped {fd:.3f} m ({fd / INCH_M:.1f} in) before the end"
                         + (f" (asked: {target:.3f} m, {target / INCH_M:.1f} in)" if target is not None else ""))
        reason = ", ".join(parts)
    mission_name = str(summary.get("mission") or (route.mission_name if route else folder.name))
    facts = [("mission", mission_name), ("seed", str(summary.get("seed", "–"))),
             ("pipebot", str(summary.get("pipebot_version"))), ("folder", str(folder))]
    repro = None
    if (folder / "mission.yaml").is_file() and summary.get("seed") is not None:
        repro = reproduce_command(folder / "mission.yaml", summary.get("seed"), summary.get("n_particles"))
    header = Header("run", f"{mission_name}, seed {summary.get('seed', '–')}", outcome, reason, tuple(facts),
                    tuple(run_struggles(summary, route, loc, failure_where, events)), tuple(run_table(summary, route)),
                    repro)
    return RunData(folder, summary, columns, events, route, header, plan_view(route, columns, summary, fail_t),
                   stabilization(columns, summary), motion(columns, fail_t), panels, entered, loc,
                   ranging(columns), energy(columns), stop_approach(route, columns, summary), tuple(notes))


# ---------------------------------------------------------------------------------- campaign


@dataclass(frozen=True)
class ConfigRow:
    """One row of the per-configuration table (the per-junction statistics of field papers).

    ``reached`` runs arrived at the entry (passed every earlier one), ``passed`` went through it;
    ``abs_switch_error_m`` is the percentile summary of |switch error| over the runs that switched
    there; ``failed_here`` counts the failure reasons of the runs that reached it but did not pass.
    """

    index: int
    type: str
    action: str
    label: str
    reached: int
    passed: int
    rate: float | None
    ci95: tuple[float, float] | None
    abs_switch_error_m: dict
    failed_here: dict


@dataclass(frozen=True)
class WorstRun:
    seed: int
    outcome: str
    reason: str
    wrong_turns: int
    max_abs_switch_error_m: float | None
    localization_max_error_m: float | None
    sim_time_s: float | None
    command: str


@dataclass(frozen=True)
class CampaignData:
    """Everything a campaign report shows."""

    folder: Path
    mission: str
    summaries: tuple[dict, ...]
    seeds: tuple[int, ...]
    aggregate: dict | None
    route: RouteData | None
    header: Header
    n_runs: int
    n_success: int
    success_ci95: tuple[float, float] | None
    failures: dict
    config_rows: tuple[ConfigRow, ...]
    switch_errors_by_type_m: dict  # fitting type -> signed switch errors (m), every run that switched
    localization_rmse_m: np.ndarray
    localization_max_error_m: np.ndarray
    wh_per_km: np.ndarray  # successful runs: energy / route length
    s_per_km: np.ndarray  # successful runs: simulated time / route length
    metrics: tuple[tuple[str, str, dict], ...]  # (name, unit, percentile summary)
    worst: tuple[WorstRun, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)


def _is_campaign(folder: Path) -> bool:
    if (folder / "aggregate.json").is_file():
        return True
    runs = folder / "runs"
    return runs.is_dir() and any(_SEED_DIR.match(p.name) for p in runs.iterdir() if p.is_dir())


def _configurations_field(summary: Mapping) -> list[dict] | None:
    """A richer per-configuration list (``configurations``: dicts with ``index`` and ``passed``), if any."""
    raw = summary.get("configurations")
    if not isinstance(raw, list) or not raw or not all(isinstance(c, dict) and "passed" in c for c in raw):
        return None
    return raw


def per_configuration(summaries: Sequence[Mapping], route: RouteData | None) -> list[ConfigRow]:
    """The per-configuration table from the runs' summaries.

    Run r reached CT i when ``configurations_passed > i - 1`` and passed it when
    ``configurations_passed > i`` (the supervisor goes through the CT array in order); its switch
    error there is ``switch_errors_m[i]``. A ``configurations`` list in the summaries (entries with
    ``index``, ``passed`` and optionally ``reached`` and ``switch_error_m``) is used instead where
    present. The last row is the route's end: reached by the runs that passed every configuration,
    passed by the successful ones.
    """
    from pipebot.io.campaign import percentile_summary, wilson_interval

    n_cfg = max([_int(s, "configurations_total") for s in summaries] + [0])
    fittings = {f.index: f for f in route.fittings} if route is not None else {}
    rows = []
    for i in range(n_cfg + 1):
        reached = passed = 0
        errs: list[float] = []
        failed: Counter = Counter()
        for s in summaries:
            total = _int(s, "configurations_total")
            rich = _configurations_field(s)
            if i == total:  # the end
                r_ok = _int(s, "configurations_passed") >= total
                p_ok = bool(s.get("success"))
                e = None
            elif i > total:
                continue
            elif rich is not None:
                entry = next((c for c in rich if c.get("index") == i), None)
                r_ok = entry is not None and bool(entry.get("reached", True))
                p_ok = entry is not None and bool(entry.get("passed"))
                e = entry.get("switch_error_m") if entry is not None else None
                if e is None:
                    se = switch_errors(s)
                    e = se[i] if i < len(se) else None
            else:
                k = _int(s, "configurations_passed")
                r_ok, p_ok = k >= i, k > i
                se = switch_errors(s)
                e = se[i] if i < len(se) else None
            reached += r_ok
            passed += r_ok and p_ok
            if r_ok and not p_ok:
                failed[str(s.get("failure") or "not passed")] += 1
            if e is not None:
                errs.append(abs(float(e)))
        f = fittings.get(i)
        if f is None and i == n_cfg:
            typ, action = "end", "stop"
        else:
            typ, action = (f.type, f.action) if f is not None else ("?", "?")
        label = f.label if f is not None else f"CT{i} {typ} {action}"
        ci = wilson_interval(passed, reached) if reached else None
        rows.append(ConfigRow(i, typ, action, label, reached, passed, passed / reached if reached else None,
                              ci, percentile_summary(errs), dict(failed.most_common())))
    return rows


def _max_abs_switch(summary: Mapping) -> float | None:
    errs = [abs(e) for e in switch_errors(summary) if e is not None]
    return max(errs) if errs else None


def worst_runs(summaries: Sequence[Mapping], mission_path: Path, limit: int = MAX_WORST_RUNS) -> list[WorstRun]:
    """The worst runs: failed ones first, then by wrong turns, largest |switch error|, largest
    localization error; each with the command that reproduces it."""
    def badness(s):
        return (bool(s.get("success")), -_int(s, "wrong_turns"), -(_max_abs_switch(s) or 0.0),
                -(num(s, "localization_max_error_m") or 0.0), int(s.get("seed", 0)))

    out = []
    for s in sorted(summaries, key=badness)[:limit]:
        outcome, reason = outcome_of(s)
        seed = int(s.get("seed", 0))
        out.append(WorstRun(seed, outcome, reason, _int(s, "wrong_turns"), _max_abs_switch(s),
                            num(s, "localization_max_error_m"), num(s, "sim_time_s"),
                            reproduce_command(mission_path, seed, s.get("n_particles"),
                                              f"runs/{s.get('mission', 'run')}-seed-{seed}")))
    return out


def _read_campaign_runs(folder: Path, notes: list[str]) -> list[dict]:
    runs = folder / "runs"
    if not runs.is_dir():
        raise PipebotError(f"{folder} has an aggregate.json but no runs/ folder: the runs' summaries are needed")
    summaries, empty = [], 0
    for d in sorted(p for p in runs.iterdir() if p.is_dir() and _SEED_DIR.match(p.name)):
        path = d / "summary.json"
        if not path.is_file():
            empty += 1
            continue
        summaries.append(read_summary(path))
    if empty:
        notes.append(f"{empty} run folder(s) under runs/ without a summary.json (unfinished runs) are left out")
    if not summaries:
        raise PipebotError(f"{folder} is a campaign folder without any finished run (no runs/seed-*/summary.json)")
    return summaries


def load_campaign(folder: Path) -> CampaignData:
    """Read and check a campaign folder; compute its figures' data and tables from the runs' summaries."""
    from pipebot.io.campaign import percentile_summary, wilson_interval

    folder = Path(folder)
    notes: list[str] = []
    agg = None
    if (folder / "aggregate.json").is_file():
        agg = _read_json(folder / "aggregate.json", "a campaign aggregate")
        if not isinstance(agg, dict):
            raise PipebotError(f"{folder / 'aggregate.json'} is not a campaign aggregate (a JSON object expected)")
        if agg.get("pipebot_version") is not None:
            _check_version(agg, folder / "aggregate.json")
    else:
        notes.append("no aggregate.json (an interrupted campaign?): everything is computed from runs/")
    summaries = sorted(_read_campaign_runs(folder, notes), key=lambda s: int(s.get("seed", 0)))
    missions = {s.get("mission") for s in summaries}
    if len(missions) > 1:
        raise PipebotError(f"{folder}/runs holds runs of different missions ({', '.join(map(str, missions))})")
    route = _try_route(folder, notes)
    mission = str(next(iter(missions)) or (route.mission_name if route else folder.name))
    n = len(summaries)
    k = sum(1 for s in summaries if s.get("success"))
    ci = wilson_interval(k, n)
    failures = Counter(str(s.get("failure") or "unknown") for s in summaries if not s.get("success"))
    failures_d = dict(sorted(failures.items(), key=lambda kv: (-kv[1], kv[0])))
    if agg is not None and isinstance(agg.get("success"), dict) and agg["success"].get("count") not in (None, k):
        notes.append(f"aggregate.json counts {agg['success'].get('count')} successes, runs/ holds {k}: "
                     "the report uses runs/")
    rows = per_configuration(summaries, route)
    by_type: dict[str, list[float]] = {}
    types = {f.index: f.type for f in route.fittings} if route is not None else {}
    for s in summaries:
        for i, e in enumerate(switch_errors(s)):
            if e is not None:
                by_type.setdefault(types.get(i, "unknown"), []).append(e)
    rmse = np.array([v for v in (num(s, "localization_rmse_m") for s in summaries) if v is not None])
    lmax = np.array([v for v in (num(s, "localization_max_error_m") for s in summaries) if v is not None])
    ok = [s for s in summaries if s.get("success")]
    wh_km, s_km = [], []
    for s in ok:
        length = num(s, "truth_route_length_m") or num(s, "route_length_m")
        if length and length > 0:
            if num(s, "energy_wh") is not None:
                wh_km.append(num(s, "energy_wh") / (length / 1000.0))
            if num(s, "sim_time_s") is not None:
                s_km.append(num(s, "sim_time_s") / (length / 1000.0))
    all_abs = [abs(e) for s in summaries for e in switch_errors(s) if e is not None]
    metrics = (
        ("localization RMSE", "m", percentile_summary(rmse.tolist())),
        ("localization max error", "m", percentile_summary(lmax.tolist())),
        ("|switch error|", "m", percentile_summary(all_abs)),
        ("mission time (successful runs)", "s", percentile_summary([num(s, "sim_time_s") for s in ok])),
        ("energy (successful runs)", "Wh", percentile_summary([num(s, "energy_wh") for s in ok])),
        ("energy per km (successful runs)", "Wh/km", percentile_summary(wh_km)),
        ("time per km (successful runs)", "s/km", percentile_summary(s_km)),
        ("final distance to end (successful runs)", "m",
         percentile_summary([num(s, "final_distance_to_end_m") for s in ok])),
    )
    seeds = tuple(int(s.get("seed", 0)) for s in summaries)
    requested = agg.get("runs_requested") if agg is not None else None
    interrupted = bool(agg.get("interrupted")) if agg is not None else False
    missing = agg.get("seeds_missing") if agg is not None else None
    worst = worst_runs(summaries, folder / "mission.yaml")
    # the header
    rate = k / n
    outcome = f"{k} / {n} runs succeeded"
    detail = (f"success rate {100 * rate:.1f} % (95 % Wilson interval {100 * ci[0]:.1f}–{100 * ci[1]:.1f} %)"
              if ci else "")
    versions = sorted({str(s.get("pipebot_version")) for s in summaries})
    facts = [("mission", mission), ("runs", f"{n}" + (f" of {requested} requested" if requested else "")
                                    + (" (interrupted)" if interrupted else "")),
             ("seeds", f"{min(seeds)}–{max(seeds)}" if seeds else "–"), ("pipebot", ", ".join(versions)),
             ("folder", str(folder))]
    struggles = []
    if failures_d:
        struggles.append("failures: " + ", ".join(f"{c} × {r}" for r, c in failures_d.items()))
    else:
        struggles.append("no run failed")
    if interrupted or missing:
        struggles.append(f"interrupted: {len(missing or [])} seed(s) have no result")
    hard = [r for r in rows if r.reached and r.rate is not None and r.rate < 1.0]
    if hard:
        r = min(hard, key=lambda r: (r.rate, r.index))
        struggles.append(f"hardest configuration: {r.label}, passed {r.passed} of {r.reached} runs that reached it")
    with_err = [r for r in rows if r.abs_switch_error_m.get("n")]
    if with_err:
        r = max(with_err, key=lambda r: r.abs_switch_error_m["p99"])
        struggles.append(f"largest p99 |switch error|: {_mm(r.abs_switch_error_m['p99'])} at {r.label}")
    if worst and not worst[0].outcome == "SUCCESS":
        struggles.append(f"worst run: seed {worst[0].seed} ({worst[0].reason}); reproduce: {worst[0].command}")
    table = [(name, f"n = {p['n']}: p50 {_g(p['p50'], unit)}, p90 {_g(p['p90'], unit)}, "
                    f"p99 {_g(p['p99'], unit)}, max {_g(p['max'], unit)}" if p["n"] else "–")
             for name, unit, p in metrics]
    table.insert(0, ("success", f"{k} / {n} ({detail})" if detail else f"{k} / {n}"))
    table.insert(1, ("wrong turns (all runs)", str(sum(_int(s, "wrong_turns") for s in summaries))))
    header = Header("campaign", f"campaign {mission}, {n} runs", outcome, detail, tuple(facts), tuple(struggles),
                    tuple(table), None)
    return CampaignData(folder, mission, tuple(summaries), seeds, agg, route, header, n, k, ci, failures_d,
                        tuple(rows), {t: np.asarray(v) for t, v in sorted(by_type.items())}, rmse, lmax,
                        np.asarray(wh_km), np.asarray(s_km), metrics, tuple(worst), tuple(notes))


# ------------------------------------------------------------------------------------- suite


@dataclass(frozen=True)
class SuiteData:
    """A folder of campaign folders (e.g. a route suite): one campaign report each, and an overview."""

    folder: Path
    campaigns: tuple[CampaignData, ...]
    header: Header
    notes: tuple[str, ...] = field(default_factory=tuple)


def load_suite(folder: Path, subfolders: Sequence[Path]) -> SuiteData:
    campaigns = tuple(load_campaign(p) for p in subfolders)
    n = sum(c.n_runs for c in campaigns)
    k = sum(c.n_success for c in campaigns)
    table = []
    for c in campaigns:
        ci = c.success_ci95
        table.append((c.folder.name, f"{c.mission}: {c.n_success} / {c.n_runs}"
                      + (f" ({100 * ci[0]:.1f}–{100 * ci[1]:.1f} %)" if ci else "")))
    struggles = [f"{c.folder.name}: " + ", ".join(f"{v} × {r}" for r, v in c.failures.items())
                 for c in campaigns if c.failures] or ["no run failed"]
    header = Header("suite", f"suite of {len(campaigns)} campaigns", f"{k} / {n} runs succeeded",
                    f"{len(campaigns)} campaigns", (("folder", str(folder)), ("campaigns", str(len(campaigns)))),
                    tuple(struggles), tuple(table), None)
    return SuiteData(Path(folder), campaigns, header, ())


# -------------------------------------------------------------------------------------- entry


def folder_kind(path: str | Path) -> str | None:
    """``"run"``, ``"campaign"`` or ``"suite"`` by the files a folder holds (no file is read); None otherwise."""
    folder = Path(path)
    if not folder.is_dir():
        return None
    if _is_campaign(folder):
        return "campaign"
    if (folder / "summary.json").is_file():
        return "run"
    if any(p.is_dir() and _is_campaign(p) for p in folder.iterdir()):
        return "suite"
    return None


def load_report_data(path: str | Path) -> RunData | CampaignData | SuiteData:
    """Read a run folder, a campaign folder or a folder of campaign folders.

    Raises
    ------
    PipebotError
        The path is not a folder, or is none of the three; ``summary.json`` is missing, not JSON or
        from an incompatible pipebot version; ``timeseries.parquet`` or ``events.json`` is truncated
        or corrupt.
    """
    folder = Path(path)
    if not folder.exists():
        raise PipebotError(f"{folder} does not exist")
    if not folder.is_dir():
        raise PipebotError(f"{folder} is not a folder (a run folder or a campaign folder is expected)")
    if _is_campaign(folder):
        return load_campaign(folder)
    if (folder / "summary.json").is_file():
        return load_run(folder)
    present = [f for f in RUN_FILES if (folder / f).exists()]
    if present:
        raise PipebotError(f"{folder} has {', '.join(present)} but no summary.json: an incomplete run folder "
                           "(simulate it again)")
    subs = sorted(p for p in folder.iterdir() if p.is_dir() and _is_campaign(p))
    if subs:
        return load_suite(folder, subs)
    raise PipebotError(f"{folder} is neither a run folder (summary.json, timeseries.parquet, ...) nor a campaign "
                       "folder (aggregate.json, runs/seed-NNNNNN/summary.json)")

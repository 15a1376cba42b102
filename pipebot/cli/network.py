"""``pipebot import-network``: a mission from a route through an EPANET network (docs/networks.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipebot.cli.app import (
    app,
    command,
    emit_json,
    refuse_overwrite,
    stderr_console,
    stdout_console,
)
from pipebot.errors import PipebotError


@app.command("import-network")
@command
def import_network_cmd(
    network: Annotated[
        str,
        typer.Argument(
            help="EPANET .inp file, or the name of a network wntr ships (Net1, Net2, Net3, Net6, ky4, ky10).",
            metavar="NET.inp|NAME",
            show_default=False,
        ),
    ],
    start: Annotated[
        str, typer.Option("--from", help="Node where the robot is inserted.", metavar="NODE", show_default=False)
    ],
    goal: Annotated[
        str, typer.Option("--to", help="Node where the mission ends.", metavar="NODE", show_default=False)
    ],
    output: Annotated[
        Path, typer.Option("--output", "-o", help="Mission file to write (YAML).", metavar="FILE", show_default=False)
    ],
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output file.")] = False,
    no_bends: Annotated[
        bool,
        typer.Option("--no-bends", help="Write every pipe straight (for schematic networks: tees, crosses, "
                     "reducers and slopes only)."),
    ] = False,
    flow_at: Annotated[
        float | None,
        typer.Option("--flow-at", metavar="HOURS", help="Flow in every pipe from an EPANET hydraulic run "
                     "of the model at this time [h].", show_default=False),
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")] = False,
) -> None:
    """Plan the robot's route through an EPANET network and write it as a mission file.

    The route is the shortest by length over the pipes the default robot can travel; bends come
    from the map's turning angles (snapped to standard elbows), tees and crosses from node
    degree, reducers from diameter changes, slopes from elevations. Needs the optional extra:
    pip install 'pipebot[networks]'.
    """
    from pipebot.io.network_import import import_network

    refuse_overwrite(output, force)
    result = import_network(network, start, goal, bends=not no_bends, flow_at_h=flow_at)
    try:
        output.write_text(result.text, encoding="utf-8")
    except OSError as exc:
        raise PipebotError(f"cannot write {output}: {exc.strerror or exc}") from None
    err = stderr_console()
    for w in result.warnings:
        err.print(w.format(), style="yellow", markup=False, soft_wrap=True)
    stats = dict(result.stats, output=str(output))
    if json_out:
        emit_json(stats)
        return
    stdout_console().print(summary_text(stats), markup=False, soft_wrap=True)


def summary_text(stats: dict) -> str:
    """The human summary of an import (what was written, the route, its configurations)."""
    c = stats["configurations"]
    exits = stats["junction_exits"]
    bends = ", ".join(f"{n} x {a}" for a, n in stats["bends_by_angle_deg"].items())
    parts = [_count(c.get("bend", 0), "bend") + (f" ({bends} deg)" if bends else "")]
    for kind in ("tee", "cross"):
        n = c.get(kind, 0)
        run, branch = exits.get(f"{kind}_run", 0), exits.get(f"{kind}_branch", 0)
        parts.append(_count(n, kind) + (f" ({run} run, {branch} branch)" if n else ""))
    parts.append(_count(c.get("reducer", 0), "reducer"))
    lines = [
        f"wrote {stats['output']}: {stats['from']} -> {stats['to']} through {stats['network']}, "
        f"{len(stats['route_pipes'])} pipes, route {stats['route_length_m']:.1f} m "
        f"({stats['pipe_length_m']:.1f} m of pipe)",
        "configurations: " + ", ".join(parts),
    ]
    if stats["bends_derived"]:
        lines.append(f"positions rebuilt for the snapped bends: largest shift from the map "
                     f"{stats['max_shift_xy_m']:.1f} m")
    else:
        lines.append("no bends derived (--no-bends)")
    if stats["flow_at_h"] is not None:
        lines.append(f"flow from an EPANET hydraulic run at {stats['flow_at_h']:g} h")
    lines.append(f"next: pipebot plan {stats['output']}")
    return "\n".join(lines)


def _count(n: int, word: str) -> str:
    plural = word + ("es" if word.endswith("ss") else "s")
    return f"{n} {word if n == 1 else plural}"

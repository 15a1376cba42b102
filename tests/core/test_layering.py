"""The core's packages import one way (pipebot/core/__init__.py), and the robot side of the loop
imports nothing of the world: read off every module's import statements (function-level too)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[2] / "pipebot" / "core"
LEAVES = {"_jit", "interp", "metrics", "outcomes"}
ALLOWED = {
    "geometry": set(),
    "planning": {"geometry", "robot"},
    "robot": {"geometry"},
    "sensing": {"geometry"},
    "localization": {"geometry", "sensing"},
    "loop": {"geometry", "planning", "robot", "sensing", "localization"},
    "tuning": {"geometry", "planning", "robot", "loop"},
}
#: what the robot side of the loop may not reach: the truth world, the plant, the world side
ROBOT_SIDE_FORBIDDEN = ("pipebot.core.loop.world_side", "pipebot.core.geometry.world",
                        "pipebot.core.robot.disturbances",
                        "pipebot.core.robot.plant", "pipebot.core.robot.body", "pipebot.core.loop.motion",
                        "pipebot.core.loop.ticks",
                        "pipebot.core.loop.evaluation", "pipebot.core.sensing")


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m.startswith("pipebot.")}


def _package(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "core" else None


@pytest.mark.parametrize("path", sorted(CORE.rglob("*.py")), ids=lambda p: str(p.relative_to(CORE)))
def test_core_packages_import_one_way(path):
    here = path.relative_to(CORE).parts[0].removesuffix(".py")
    for mod in _imports(path):
        assert not mod.startswith(("pipebot.io", "pipebot.cli", "pipebot.viz")), f"{path.name} imports {mod}"
        pkg = _package(mod)
        if pkg is None or pkg == here or pkg in LEAVES:
            continue
        assert here not in LEAVES, f"the leaf {here} imports {mod}"
        assert pkg in ALLOWED[here], f"{path.relative_to(CORE)} ({here}) imports {mod} ({pkg})"


def test_the_robot_side_imports_nothing_of_the_world():
    mods = _imports(CORE / "loop" / "robot_side.py")
    bad = sorted(m for m in mods if m.startswith(ROBOT_SIDE_FORBIDDEN))
    assert not bad, bad

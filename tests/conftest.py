from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


@pytest.fixture
def plan_text():
    """Plan a mission given as YAML text."""
    from pipebot.io.mission_file import load_mission_text, plan_loaded

    def _plan(text: str):
        return plan_loaded(load_mission_text(text, "test.yaml"))

    return _plan

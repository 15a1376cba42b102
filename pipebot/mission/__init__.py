"""Mission file schema: frozen pydantic models, no IO."""

from pipebot.mission.control import Controller
from pipebot.mission.filter import FilterConfig
from pipebot.mission.robot import Motor, Robot
from pipebot.mission.root import SCHEMA_VERSION, Mission
from pipebot.mission.route import (
    Bend,
    Cross,
    End,
    Material,
    Network,
    Node,
    Pipe,
    Reducer,
    Side,
    Straight,
    Tee,
)
from pipebot.mission.scenario import Scenario
from pipebot.mission.sensors import Sensors, Ultrasonic

__all__ = [
    "SCHEMA_VERSION",
    "Bend",
    "Controller",
    "Cross",
    "End",
    "FilterConfig",
    "Material",
    "Mission",
    "Motor",
    "Network",
    "Node",
    "Pipe",
    "Reducer",
    "Robot",
    "Scenario",
    "Sensors",
    "Side",
    "Straight",
    "Tee",
    "Ultrasonic",
]

"""The robot-input events and navigation settings of the agent's RobotInputs, as the virtual robot uses
them. They are defined once, in pnav.agent.inputs; this module names them for the rig's code."""

from __future__ import annotations

from pnav.agent.inputs import (
    CameraFrame,
    Detections,
    Goals,
    InputEvent,
    MapUpdate,
    NavigationSettings,
)

__all__ = [
    "CameraFrame",
    "Detections",
    "Goals",
    "InputEvent",
    "MapUpdate",
    "NavigationSettings",
]

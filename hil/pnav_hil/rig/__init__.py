"""The closed-loop rig: every part of the virtual robot on one timeline, with the agent in the loop."""

from pnav_hil.rig.assembly import POLICIES, RailSample, Rig, RigConfig, load_world
from pnav_hil.rig.clock import ClockDoor, DoorKeeper, RigClock, RigError
from pnav_hil.rig.faults import FAULTS, FaultRecord, FaultSpec

__all__ = [
    "FAULTS",
    "POLICIES",
    "ClockDoor",
    "DoorKeeper",
    "FaultRecord",
    "FaultSpec",
    "RailSample",
    "Rig",
    "RigClock",
    "RigConfig",
    "RigError",
    "load_world",
]

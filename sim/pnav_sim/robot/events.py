"""The robot-input events of the agent's RobotInputs (design: ISSUE12-DESIGN.md section 1) that are not
already pnav.agent.types, and the navigation settings RobotInputs.apply takes.

PROVISIONAL: pnav.agent.inputs (the agent's) defines these; until it lands on main they are defined here to
the spec, and the rig's code imports them from this module only. When pnav.agent.inputs exists this module
re-exports its classes instead, so there is one definition.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import DriveFeedback, LaserScan, Odometry, ParticleCloud, Plan, VelocityCommand
from pnav.geometry import Pose2D


@dataclass(frozen=True)
class MapUpdate:
    """The static map (nav_msgs/OccupancyGrid on /map), sent once at start."""

    stamp_s: float
    map: OccupancyMap


@dataclass(frozen=True)
class Goals:
    """The waypoints to drive to in order; loop: start again at the first after the last."""

    stamp_s: float
    waypoints: tuple[Pose2D, ...]
    loop: bool = False


@dataclass(frozen=True)
class CameraFrame:
    """A camera image was taken at stamp_s (the FOV overlap monitor takes the robot's pose then)."""

    stamp_s: float


@dataclass(frozen=True)
class Detections:
    """The detector's result for the frame taken at stamp_s: people as (x_m, y_m, radius_m), map frame."""

    stamp_s: float
    people: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class NavigationSettings:
    """What the robot's localization, detector and stack take from the coordinator."""

    max_particles: int
    amcl_beams: int
    yolo_wait_ms: int
    controller_frequency_hz: int


InputEvent = (
    LaserScan
    | Odometry
    | ParticleCloud
    | Plan
    | VelocityCommand
    | DriveFeedback
    | MapUpdate
    | Goals
    | CameraFrame
    | Detections
)

__all__ = [
    "CameraFrame",
    "Detections",
    "Goals",
    "InputEvent",
    "MapUpdate",
    "NavigationSettings",
]

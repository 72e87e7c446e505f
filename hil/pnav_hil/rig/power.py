"""The robot's power tree in the rig: what each rail of the PDMS board carries at an instant.

- motor_24v: the drives' supply currents from the motor model (pnav_sim.drives.DriveBank), at the motor
  model's bus voltage. Its relay ("motors") is the drives' DC bus: open, the drives produce no torque and
  the board's sensor reads no current (the harness gates the channel).
- compute_19v5: the Jetson module's rails (the virtual Jetson's tegrastats rails) through the carrier's
  regulators. Its relay ("compute") gates the channel as the motors relay does.
- hub_5v: the board itself (the Mega and its USB bridge, the relay module) and the USB loads the relays
  "lidar" and "camera" switch: an open relay takes its load off the rail.
- input_12v: hub_5v and compute_19v5 through their converters from the 12 V input.
The rails are the firmware's (docs/hardware.md); a profile with other rail names is refused by name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pnav.board_profile import BoardProfile
from pnav.errors import PnavError

MOTOR_RAIL = "motor_24v"
COMPUTE_RAIL = "compute_19v5"
HUB_RAIL = "hub_5v"
INPUT_RAIL = "input_12v"
RIG_RAILS = (MOTOR_RAIL, COMPUTE_RAIL, HUB_RAIL, INPUT_RAIL)
# Loads on the USB hub, in W at 5 V: the Mega 2560 with its 16U2 and the relay module's optocouplers;
# a 2D LiDAR spinning (RPLiDAR A3 / LDS-01 class, ~0.5 A); a depth camera streaming (RealSense class, ~0.7 A).
BOARD_W = 0.5
LIDAR_W = 2.5
CAMERA_W = 3.5
# The carrier board's regulators from 19.5 V to the module's rails, and the 12 V -> 5 V and 12 V -> 19.5 V
# converters: buck converters of this class run near 90 % at these loads.
CARRIER_EFFICIENCY = 0.9
CONVERTER_EFFICIENCY = 0.9


@dataclass(frozen=True)
class RailTruth:
    """The true power and current of every rail at one instant."""

    power_w: Mapping[str, float]
    current_a: Mapping[str, float]


class PowerTree:
    def __init__(self, board: BoardProfile) -> None:
        names = {rail.name for rail in board.rails}
        missing = [name for name in RIG_RAILS if name not in names]
        if missing:
            raise PnavError(
                f"profile {board.source} has no rail {', '.join(missing)} for the rig",
                f"give the PDMS board's rails ({', '.join(RIG_RAILS)}) as the firmware names them",
            )
        self.voltage_v = {rail.name: rail.nominal_voltage_v or 0.0 for rail in board.rails}

    def rails(
        self,
        *,
        motor_bus_current_a: float,
        jetson_power_w: float,
        relays: Mapping[str, bool],
    ) -> RailTruth:
        """What each rail carries now; relays by name (a relay the profile lacks counts as closed)."""
        power = {
            MOTOR_RAIL: motor_bus_current_a * self.voltage_v[MOTOR_RAIL]
            if relays.get("motors", True)
            else 0.0,
            COMPUTE_RAIL: jetson_power_w / CARRIER_EFFICIENCY if relays.get("compute", True) else 0.0,
            HUB_RAIL: BOARD_W
            + (LIDAR_W if relays.get("lidar", True) else 0.0)
            + (CAMERA_W if relays.get("camera", True) else 0.0),
        }
        power[INPUT_RAIL] = (power[HUB_RAIL] + power[COMPUTE_RAIL]) / CONVERTER_EFFICIENCY
        current = {name: watts / self.voltage_v[name] for name, watts in power.items()}
        return RailTruth(power, current)

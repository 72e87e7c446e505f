"""The robot's set of virtual drives on one CAN network, with the motor model supplying their currents.

`DriveBank.step(dt_s)` advances every drive's velocity loop, computes each motor's current from the robot's
motion (pnav_sim.motor_model) and lets the drives send what is due. `wheel_states()` is the simple typed view
the Box2D world and the power rails use: velocity actual and current per drive.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import canopen
from canopen.objectdictionary import export_od

from pnav.clock import Clock
from pnav.errors import PnavError
from pnav.motors.interface import MotorConfig, motors_from_profile
from pnav.profile import Profile
from pnav_sim.drives.drive import VirtualDrive
from pnav_sim.motor_model import DriveTrainModel


@dataclass(frozen=True)
class DriveState:
    """One virtual drive. velocity_rpm is in the drive's own sign; wheel_rpm is forward-positive.

    error_code is 0x603F, error_history every error the drive raised since it booted (oldest first),
    host_losses how often it lost a heartbeat it consumes. After the last loss: host_loss_detected_after_s
    is how long after the last heartbeat it noticed (its consumer time, to a tick),
    host_loss_stopped_after_s how long after it the motor was at rest (None while still turning), both on
    the drive's own clock."""

    name: str
    node_id: int
    state: str
    velocity_rpm: float
    wheel_rpm: float
    current_ma: float
    bus_current_ma: float
    power_w: float
    error_code: int = 0
    error_history: tuple[int, ...] = ()
    host_losses: int = 0
    host_loss_detected_after_s: float | None = None
    host_loss_stopped_after_s: float | None = None


class DriveBank:
    """Virtual drives for the profile's [[motors]] (or a subset of their node ids) on `network`."""

    def __init__(
        self,
        profile: Profile,
        network: canopen.Network,
        clock: Clock,
        node_ids: list[int] | None = None,
        *,
        rpdo_event_timer: bool = True,
    ) -> None:
        """rpdo_event_timer=False: drives without the optional RPDO deadline (0x1400:5)."""
        self.model = DriveTrainModel.from_profile(profile)
        by_node = {motor.node_id: motor for motor in motors_from_profile(profile)}
        wanted = node_ids if node_ids is not None else sorted(by_node)
        unknown = [node_id for node_id in wanted if node_id not in by_node]
        if unknown:
            raise PnavError(
                f"node ids {unknown} are not in the profile's [[motors]] ({sorted(by_node)})",
                "pass --nodes with ids from the profile or give another --profile",
            )
        self.clock = clock
        self.motors: list[MotorConfig] = [by_node[node_id] for node_id in wanted]
        self.drives = {
            motor.node_id: VirtualDrive(
                motor.node_id,
                network,
                max_motor_rpm=self.model.kinematics.max_motor_rpm,
                rpdo_event_timer=rpdo_event_timer,
            )
            for motor in self.motors
        }
        self._wheel_order = list(self.model.kinematics.wheel_names)
        self._power_w = {motor.node_id: 0.0 for motor in self.motors}
        self._bus_current_ma = {motor.node_id: 0.0 for motor in self.motors}
        # The drives are powered when the bank is made: they boot (boot-up message, PRE-OPERATIONAL) now,
        # before any master can talk to them.
        now_s = clock.now_s()
        for drive in self.drives.values():
            drive.step_comms(now_s)

    def step(self, dt_s: float) -> None:
        for drive in self.drives.values():
            drive.step_motion(dt_s)
        self._update_currents()
        now_s = self.clock.now_s()
        for drive in self.drives.values():
            drive.step_comms(now_s)

    def _update_currents(self) -> None:
        rpm = [0.0] * len(self._wheel_order)
        accel = [0.0] * len(self._wheel_order)
        positions: dict[int, int] = {}
        for motor in self.motors:
            if motor.name not in self._wheel_order:
                continue
            index = self._wheel_order.index(motor.name)
            positions[motor.node_id] = index
            drive = self.drives[motor.node_id]
            rpm[index] = motor.direction * drive.velocity_rpm
            accel[index] = motor.direction * drive.accel_rpm_per_s
        electrical = self.model.motors(rpm, accel)
        for motor in self.motors:
            index_or_none = positions.get(motor.node_id)
            if index_or_none is None:
                continue
            state = electrical[index_or_none]
            drive = self.drives[motor.node_id]
            if not drive.power_stage_on:  # no DC bus: no current, no power
                drive.set_current_ma(0.0)
                self._power_w[motor.node_id] = self._bus_current_ma[motor.node_id] = 0.0
                continue
            drive.set_current_ma(motor.direction * state.phase_current_a * 1000.0)
            self._power_w[motor.node_id] = state.power_w
            self._bus_current_ma[motor.node_id] = state.bus_current_a * 1000.0

    def wheel_states(self) -> list[DriveState]:
        states = []
        for motor in self.motors:
            drive = self.drives[motor.node_id]
            loss = drive.host_loss
            states.append(
                DriveState(
                    name=motor.name,
                    node_id=motor.node_id,
                    state=drive.state,
                    velocity_rpm=drive.velocity_rpm,
                    wheel_rpm=motor.direction * drive.velocity_rpm / self.model.kinematics.gear_ratio,
                    current_ma=drive.current_ma,
                    bus_current_ma=self._bus_current_ma[motor.node_id],
                    power_w=self._power_w[motor.node_id],
                    error_code=drive.error_code,
                    error_history=tuple(drive.error_history),
                    host_losses=drive.host_losses,
                    host_loss_detected_after_s=None if loss is None else loss.detected_s - loss.last_heard_s,
                    host_loss_stopped_after_s=None
                    if loss is None or loss.stopped_s is None
                    else loss.stopped_s - loss.last_heard_s,
                )
            )
        return states

    def motor_power_w(self) -> float:
        """All motors together, as the 24 V motor rail sees them."""
        return sum(self._power_w.values())

    def export_eds(self, folder: Path) -> list[Path]:
        """Write each drive's object dictionary as an EDS file (node_<id>.eds)."""
        folder.mkdir(parents=True, exist_ok=True)
        paths = []
        for node_id, drive in self.drives.items():
            path = folder / f"node_{node_id}.eds"
            export_od(drive.node.object_dictionary, str(path))
            paths.append(path)
        return paths

    def run_realtime(self, stop: threading.Event, tick_s: float = 0.005) -> None:
        """Step in real time (the clock must be a real one) until stop is set."""
        last_s = self.clock.now_s()
        next_s = last_s
        while not stop.is_set():
            next_s += tick_s
            self.clock.sleep_s(next_s - self.clock.now_s())
            now_s = self.clock.now_s()
            self.step(now_s - last_s)
            last_s = now_s

"""The host's own parts on the rig's timeline, for the rig's tests: the board link (pnav.link.Board on the
real firmware in simavr), the MotorController (CiA 402 on the virtual drives), one process, one clock."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pnav.geometry import Twist
from pnav.link.board import Board
from pnav.link.core import TelemetryReceived
from pnav.motors.controller import MotorController
from pnav.motors.interface import CanConfig, MotorError
from pnav.power.meter import BoardSample
from pnav_hil.rig import Rig, RigConfig

CYCLE_S = 0.02
# The board's reading of a rail against the truth (tests/host/test_link_hil.py: +-2 % of reading and a few
# LSBs at the low end; the INA169 at 1 V/A resolves 4.9 mA, 0.12 W at 24 V).
READING_ERROR = 0.02
MOTOR_LOW_END_W = 3 * 0.0049 * 24.0


@dataclass
class HostOnRig:
    rig: Rig
    link: Board
    controller: MotorController
    samples: list[BoardSample]

    def drive(self, twist: Twist, seconds: float, *, refused_ok: bool = False) -> None:
        """The host's 50 Hz cycle for `seconds`; refused_ok: go on while the controller refuses commands (a
        fault latched), as the agent does."""
        for _ in range(round(seconds / CYCLE_S)):
            try:
                self.controller.command(twist)
            except MotorError:
                if not refused_ok:
                    raise
            self.link.poll()
            self.rig.clock.sleep_s(CYCLE_S)
            self.controller.step()

    def close(self) -> None:
        self.controller.shutdown()
        self.link.close()
        self.rig.close()

    def channel_mean(self, index: int, since_s: float) -> float:
        """The board's mean reading of a channel (milli-units) over the windows since since_s."""
        values = [s.mean_milli[index] for s in self.samples if s.timestamp_us / 1e6 >= since_s]
        assert values, f"no telemetry since {since_s} s"
        return float(np.mean(values))


def host_on_rig(tmp_path: Path, firmware: Path, seed: int = 1, **config: Any) -> HostOnRig:
    rig = Rig(
        RigConfig("turtlebot_waffle", "turtlebot3", "default", seed=seed, firmware=firmware, **config),
        tmp_path,
    )
    rig.start()
    link = Board(str(rig.board_port), rig.board_profile, rig.clock, poll_s=0.01)
    rig.attach_board_link(link)
    samples: list[BoardSample] = []

    def keep(event: object) -> None:
        if isinstance(event, TelemetryReceived):
            samples.append(event.sample)

    link.listeners.append(keep)
    link.connect(timeout_s=5.0)
    link.set_relay("motors", True)  # waits for the board's ACK
    interface, _, channel = rig.can_spec.partition(":")
    can = dataclasses.replace(CanConfig.from_profile(rig.profile), interface=interface, channel=channel)
    controller = MotorController.from_profile(rig.profile, rig.clock, can=can)
    controller.start()
    return HostOnRig(rig, link, controller, samples)


def truth_mean(rig: Rig, key: str, since_s: float) -> float:
    """The true mean of a rail's power (or of motor_w, jetson_w) over the samples since since_s."""
    values = [
        sample.rails_w[key] if key in sample.rails_w else getattr(sample, key)
        for sample in rig.rail_truth
        if sample.stamp_s >= since_s
    ]
    return float(np.mean(values))

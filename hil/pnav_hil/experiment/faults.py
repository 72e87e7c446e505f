"""The fault scenarios of the loop (issue 12), each an `experiment --fault NAME` option and a test.

Each names what the rig injects (mid-loop: FAULT_AT_S simulated seconds after the start, when the robot
drives on every world) and the state the run must end in: the robot stops safely or slows to keep
TTC >= t_d, the agent reconnects and goes on where it can, and the recording keeps every message before
and after, the gap counted, not filled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pnav.agent.types import FloatArray
from pnav.errors import PnavError
from pnav_hil.experiment.series import GroundTruth, Measured, Series
from pnav_hil.rig.faults import DEFAULT_DURATION_S

# Mid-loop: this many simulated seconds after the start (the robot is driving by then on every world).
FAULT_AT_S = 8.0


@dataclass(frozen=True)
class Fault:
    name: str
    description: str
    expected: str  # the defined state the run ends in
    duration_s: float = 0.0  # how long the fault lasts (0: an event, or until the end)


FAULTS: tuple[Fault, ...] = (
    Fault(
        "board-reset",
        "the PDMS board resets mid-loop (the firmware restarts in simavr)",
        "the agent re-handshakes and the telemetry resumes; the reset is counted (board_resets) and the "
        "motor relay comes back only when the agent asks; the loops go on",
    ),
    Fault(
        "serial-unplug",
        "the board's serial port is unplugged for 2 s",
        "the agent reports the link lost, reconnects when the port returns; the telemetry gap is counted "
        "(no readings invented); the board's heartbeat failsafe opens the motor relay, so the robot stops "
        "during the gap and drives on after it",
        duration_s=DEFAULT_DURATION_S["serial-unplug"],
    ),
    Fault(
        "drive-heartbeat",
        "one drive stops sending its heartbeat",
        "the agent sees the drive lost and quick-stops every drive; the robot stops and stays stopped",
    ),
    Fault(
        "can-vanish",
        "the CAN adapter vanishes (its port closes)",
        "the drives lose the host's heartbeat and quick-stop; the agent reports the bus lost; the robot "
        "stops",
    ),
    Fault(
        "dvfs-refused",
        "the Jetson refuses DVFS writes (a kernel that rejects the setting)",
        "the agent reports the refused write and runs on at the clocks it has; TTC stays >= t_d",
    ),
    Fault(
        "person-ahead",
        "a person steps in front of the robot for 5 s",
        "the coordinator caps the speed (or stops the robot) so that the measured TTC stays >= t_d; the "
        "loop goes on once the person has passed",
        duration_s=DEFAULT_DURATION_S["person-ahead"],
    ),
)
FAULT_NAMES = tuple(fault.name for fault in FAULTS)


def fault_named(name: str) -> Fault:
    for fault in FAULTS:
        if fault.name == name:
            return fault
    raise PnavError(f"unknown fault {name!r}", f"use one of {', '.join(FAULT_NAMES)}")


# --------------------------------------------------------------------------------- judging a fault's run

# The robot is at rest below this true speed; it must be at rest this long after a fault that stops it.
REST_SPEED_M_S = 0.02
STOP_WITHIN_S = 1.5
# Telemetry must come again this long after a fault of the link ends.
RESUME_WITHIN_S = 5.0


@dataclass(frozen=True)
class FaultCheck:
    name: str
    met: bool
    detail: str

    def to_json(self) -> dict[str, object]:
        return {"name": self.name, "met": self.met, "detail": self.detail}


def true_speed_m_s(truth: GroundTruth) -> Series:
    """The robot's true speed between consecutive scans (the rig's ground truth)."""
    if len(truth.scan_s) < 2:
        return Series()
    dt = np.diff(truth.scan_s)
    distance = np.hypot(np.diff(truth.true_pose[:, 0]), np.diff(truth.true_pose[:, 1]))
    return Series(truth.scan_s[1:].copy(), distance / np.maximum(dt, 1e-9))


def _longest_gap_s(times: FloatArray, start_s: float, end_s: float) -> float:
    """The longest time without a message between start_s and end_s (the edges count)."""
    inside = times[(times >= start_s) & (times <= end_s)]
    edges = np.concatenate(([start_s], inside, [end_s]))
    return float(np.max(np.diff(edges))) if len(edges) > 1 else end_s - start_s


def judge(
    fault: Fault, measured: Measured, truth: GroundTruth, *, at_s: float, t_d_s: float
) -> list[FaultCheck]:
    """Whether a run with `fault` injected at at_s ended in the fault's defined state."""
    end_s = at_s + fault.duration_s
    power_s = measured.recording.power_s
    before = int(np.sum(power_s < at_s))
    after = int(np.sum(power_s > end_s + RESUME_WITHIN_S))
    checks = [
        FaultCheck(
            "the recording holds the board's telemetry before and after the fault",
            before > 0 and after > 0,
            f"{before} readings before {at_s:g} s, {after} after {end_s + RESUME_WITHIN_S:g} s",
        )
    ]
    ttc = measured.ttc_s.values
    lowest = float(np.min(ttc)) if len(ttc) else math.nan
    checks.append(
        FaultCheck(
            "the measured TTC never fell below t_d",
            bool(len(ttc)) and lowest >= t_d_s,
            f"min {lowest:.2f} s against t_d {t_d_s:g} s" if len(ttc) else "no TTC recorded",
        )
    )
    speed = true_speed_m_s(truth)
    kinds = {kind for _, kind, _ in measured.events}
    link = measured.link_counters
    if fault.name == "board-reset":
        checks.append(
            FaultCheck(
                "the agent saw the reset and counted it",
                link.get("board_resets", 0) >= 1,
                f"board_resets {link.get('board_resets', 0)}, rehandshakes {link.get('rehandshakes', 0)}",
            )
        )
    if fault.name == "serial-unplug":
        gap = _longest_gap_s(power_s, at_s - 1.0, end_s + RESUME_WITHIN_S)
        checks.append(
            FaultCheck(
                "the telemetry gap is in the recording, not filled",
                gap >= 0.8 * fault.duration_s,
                f"longest gap {gap:.2f} s around the {fault.duration_s:g} s unplug",
            )
        )
        checks.append(
            FaultCheck(
                "the agent reconnected and counted it",
                link.get("reconnects", 0) >= 1,
                f"reconnects {link.get('reconnects', 0)}",
            )
        )
    if fault.name in ("drive-heartbeat", "can-vanish"):
        later = speed.within(at_s + STOP_WITHIN_S, math.inf).values
        checks.append(
            FaultCheck(
                "the robot stopped and stayed stopped",
                bool(len(later)) and float(np.max(later)) < REST_SPEED_M_S,
                f"true speed at most {float(np.max(later)) if len(later) else math.nan:.3f} m/s from "
                f"{at_s + STOP_WITHIN_S:g} s on",
            )
        )
    if fault.name == "dvfs-refused":
        checks.append(
            FaultCheck(
                "the agent reported the refused write",
                "dvfs_error" in kinds,
                f"events: {', '.join(sorted(kinds)) or 'none'}",
            )
        )
    if fault.name in ("board-reset", "serial-unplug", "dvfs-refused", "person-ahead"):
        moving = speed.within(end_s + RESUME_WITHIN_S, math.inf).values
        checks.append(
            FaultCheck(
                "the robot went on after the fault",
                bool(len(moving)) and float(np.max(moving)) >= REST_SPEED_M_S,
                f"true speed up to {float(np.max(moving)) if len(moving) else 0.0:.2f} m/s after "
                f"{end_s + RESUME_WITHIN_S:g} s",
            )
        )
    return checks

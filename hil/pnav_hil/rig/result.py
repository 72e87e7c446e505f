"""RigRun: what one rig run leaves for the experiment, and its JSON file (rig.json).

The agent's own record is its bag and rrd (what the host measured). Beside them the rig keeps the ground
truth the agent never saw: the true pose and MCL's estimate at every scan with the true TTC, the loops as
the true pose drove them, the virtual Jetson's clocks, rails and task latencies, the true power of every
rail, the settings the robot took, and the faults injected. Times are simulated seconds of the rig's
timeline (the agent's stamps in lock-step; in real time the agent stamps on its own clock).

rig.json is written with sorted keys and exact floats: the same seed gives the same bytes.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pnav_hil.rig.assembly import RailSample
from pnav_hil.rig.faults import FaultRecord
from pnav_sim.robot.channel import AppliedSettings
from pnav_sim.robot.robot import JetsonTruth, LoopTruth, ScanTruth

RIG_FILE = "rig.json"
FORMAT = "pnav-rig-run"
FORMAT_VERSION = 1


@dataclass
class RigRun:
    profile: str
    world: str
    policy: str
    seed: int
    loops_requested: int
    realtime: bool
    simavr: bool
    waypoints: list[tuple[float, float]]
    bag: Path | None  # the agent's recording, relative to the run's folder
    rrd: Path | None
    end_s: float
    stop_reason: str
    agent_error: str = ""
    scans: list[ScanTruth] = field(default_factory=list)
    loops: list[LoopTruth] = field(default_factory=list)
    jetson: list[JetsonTruth] = field(default_factory=list)
    rails: list[RailSample] = field(default_factory=list)
    settings: list[AppliedSettings] = field(default_factory=list)
    faults: list[FaultRecord] = field(default_factory=list)
    board: dict[str, Any] = field(default_factory=dict)

    @property
    def loops_completed(self) -> int:
        return sum(1 for loop in self.loops if loop.finish_s is not None)

    @property
    def completed(self) -> bool:
        return self.loops_completed >= self.loops_requested

    def finish_times_s(self) -> list[float]:
        return [loop.finish_s - loop.start_s for loop in self.loops if loop.finish_s is not None]

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = _jsonable(
            {
                "format": FORMAT,
                "version": FORMAT_VERSION,
                "profile": self.profile,
                "world": self.world,
                "policy": self.policy,
                "seed": self.seed,
                "loops_requested": self.loops_requested,
                "loops_completed": self.loops_completed,
                "realtime": self.realtime,
                "simavr": self.simavr,
                "waypoints": [list(point) for point in self.waypoints],
                "bag": None if self.bag is None else str(self.bag),
                "rrd": None if self.rrd is None else str(self.rrd),
                "end_s": self.end_s,
                "stop_reason": self.stop_reason,
                "agent_error": self.agent_error,
                "scans": [asdict(scan) for scan in self.scans],
                "loops": [asdict(loop) for loop in self.loops],
                "jetson": [asdict(sample) for sample in self.jetson],
                "rails": [asdict(sample) for sample in self.rails],
                "settings": [
                    {"stamp_s": record.stamp_s, **asdict(record.requested), "refused": record.refused}
                    for record in self.settings
                ],
                "faults": [asdict(record) for record in self.faults],
                "board": self.board,
            }
        )
        return data

    def write(self, folder: Path) -> Path:
        path = Path(folder) / RIG_FILE
        path.write_text(json.dumps(self.to_json(), sort_keys=True, indent=1, allow_nan=False) + "\n")
        return path


def _jsonable(value: Any) -> Any:
    """Tuples as lists, infinities and NaN as null (strict JSON), everything else as it is."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(key): _jsonable(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(item) for item in value]
    if isinstance(value, Path):
        return str(value)
    return value


def load_run(folder: Path) -> dict[str, Any]:
    """A run's rig.json, as written (dictionaries: for scripts and the experiment's report)."""
    path = Path(folder) / RIG_FILE
    data: dict[str, Any] = json.loads(path.read_text())
    if data.get("format") != FORMAT:
        from pnav.errors import PnavError

        raise PnavError(f"{path} is not a rig run", "give the folder `pnav rig --out` wrote")
    return data

"""A rerun recording (.rrd) of a simulated run: the walls and waypoints once, then per scan the true and
estimated robot pose, the path, the scan, the people and the particles on the `sim_time` timeline.
No viewer and no network: the stream only saves to a file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pnav.errors import PnavError
from pnav_sim.world.layouts import Layout, Pose
from pnav_sim.world.lidar import Scan
from pnav_sim.world.mapfile import FloatArray


def check_writable(path: Path, label: str) -> None:
    """Refuses an output that cannot be written, before the work that makes it (and leaves no file)."""
    existed = path.exists()
    folder = next(parent for parent in path.parents if parent.exists())
    if not folder.is_dir():
        raise PnavError(f"{label} {path} cannot be written ({folder} is a file)", "give a path in a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("ab"):
            pass
    except OSError as error:
        raise PnavError(
            f"{label} {path} cannot be written ({error.strerror or error})",
            "give a path in a writable folder",
        ) from error
    if not existed:
        path.unlink()


class RunRecorder:
    def __init__(self, path: str | Path, layout: Layout, *, application_id: str = "pnav_sim") -> None:
        import rerun as rr

        self._rr = rr
        self.path = Path(path)
        check_writable(self.path, "recording")
        self.stream = rr.RecordingStream(application_id, recording_id=f"{layout.name}-run")
        self.stream.save(self.path)
        walls = [[(float(a), float(b)), (float(c), float(d))] for a, b, c, d in layout.segments]
        self.stream.log("world/walls", rr.LineStrips2D(walls, colors=[(0, 0, 0)], radii=0.02), static=True)
        if layout.waypoints:
            loop = [*layout.waypoints, layout.waypoints[0]]
            self.stream.log("world/waypoints", rr.LineStrips2D([loop], colors=[(60, 170, 60)]), static=True)
        self._path: list[tuple[float, float]] = []
        self.frames = 0

    def log(
        self,
        time_s: float,
        true_pose: Pose,
        scan: Scan | None = None,
        people: FloatArray | None = None,
        particles: FloatArray | None = None,
        estimate: Pose | None = None,
    ) -> None:
        rr = self._rr
        stream = self.stream
        stream.set_time("sim_time", duration=time_s)
        x, y, yaw = true_pose
        self._path.append((x, y))
        stream.log(
            "world/robot", rr.Arrows2D(origins=[(x, y)], vectors=[(0.3 * math.cos(yaw), 0.3 * math.sin(yaw))])
        )
        stream.log("world/path", rr.LineStrips2D([self._path], colors=[(30, 90, 220)]))
        if scan is not None:
            stream.log("world/scan", rr.Points2D(scan.points_world(), colors=[(230, 20, 20)], radii=0.02))
        if people is not None and people.size:
            stream.log(
                "world/people", rr.Points2D(people[:, :2], radii=people[:, 2], colors=[(255, 150, 40)])
            )
        if particles is not None:
            stream.log("localization/particles", rr.Points2D(np.asarray(particles)[:, :2], radii=0.01))
        if estimate is not None:
            ex, ey, eyaw = estimate
            stream.log(
                "localization/estimate",
                rr.Arrows2D(origins=[(ex, ey)], vectors=[(0.3 * math.cos(eyaw), 0.3 * math.sin(eyaw))]),
            )
            stream.log("localization/position_error_m", rr.Scalars(math.hypot(ex - x, ey - y)))
        self.frames += 1

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()

"""ROS 2 over DDS (pnav.ros.ros2) figures on this machine, loopback only.

- Decoding a 360-beam sensor_msgs/LaserScan from its CDR bytes (Cyclone's Python types): target 0.5 ms, so a
  20 Hz scan costs 1 % of a core.
- Decoding a 2,000-particle nav2_msgs/ParticleCloud (Nav2's default max_particles): numpy over the bytes,
  target 1 ms; Cyclone's own decoder for comparison (no target: the reason for the numpy path).
- Scan latency, publisher to reader, between two processes on one DDS domain over 127.0.0.1 (multicast
  off): the median and the 95th percentile of the wall time from write to take, no target (a 10 Hz scan
  lasts 100 ms; the agent polls every step on top of this).
- SetParameters round trip: want() to the node's confirmation, client and server in one process, median.

CPU figures are the median of 7 batches' mean process time (the machine is shared); latencies are wall
time. A figure whose work did not happen (no sample arrived, nothing was confirmed) fails.
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "host"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import per_call_s  # noqa: E402

from pnav.agent.types import LaserScan, ParticleCloud  # noqa: E402
from pnav.ros.ros2 import convert, msgs  # noqa: E402
from pnav.ros.ros2.dds import (  # noqa: E402
    SENSOR_DATA,
    DdsConfig,
    DomainLock,
    Participant,
    topic_name,
    wait_until,
)
from pnav.ros.ros2.parameters import Outcome, ParameterServer, SetParametersClient  # noqa: E402

LATENCY_SAMPLES = 100
FIRST_BENCH_DOMAIN = 100  # held as tests/ros/ros2 hold theirs (DomainLock), so neither sees the other
PUBLISHER = textwrap.dedent(
    """
    import sys, time, numpy as np
    from pnav.agent.types import LaserScan
    from pnav.ros.ros2 import convert, msgs
    from pnav.ros.ros2.dds import SENSOR_DATA, DdsConfig, Participant, topic_name, wait_until
    participant = Participant(DdsConfig.from_environment())
    writer = participant.writer(topic_name("/scan"), msgs.LaserScan, SENSOR_DATA)
    assert wait_until(lambda: writer.matched_count() > 0, 30.0)
    scan = LaserScan(0.0, -3.14159, 3.14159 / 180, np.full(360, 2.0), 0.12, 3.5)
    for _ in range(int(sys.argv[1])):
        message = convert.laser_scan_msg(scan, "base_scan")
        message.header.stamp = convert.time_msg(time.time())
        writer.write(message)
        time.sleep(0.02)
    time.sleep(0.5)
    participant.close()
    """
)


def latency(config: DdsConfig) -> list[float]:
    """Write-to-take wall times of scans from another process."""
    participant = Participant(config)
    reader = participant.reader(topic_name("/scan"), msgs.LaserScan, SENSOR_DATA.with_depth(50))
    with tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, **config.environment(Path(folder) / "cyclonedds.xml")}
        env.pop("ROS_LOCALHOST_ONLY", None)
        process = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(LATENCY_SAMPLES)], env=env)
        delays: list[float] = []
        deadline = time.monotonic() + 60.0
        try:
            while len(delays) < LATENCY_SAMPLES and time.monotonic() < deadline:
                for message, _ in reader.take():
                    delays.append(time.time() - convert.stamp_s(message.header.stamp))
                time.sleep(0.0005)
        finally:
            process.wait(timeout=60)
            participant.close()
    if len(delays) < LATENCY_SAMPLES // 2:
        raise RuntimeError(f"only {len(delays)} of {LATENCY_SAMPLES} scans arrived")
    return delays


def round_trip_s(config: DdsConfig, calls: int = 20) -> float:
    robot, agent = Participant(config), Participant(config)
    server = ParameterServer(robot, "/amcl", {"max_particles": 2000})
    client = SetParametersClient(agent, "/amcl")
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            server.service()
            stop.wait(0.0005)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    times: list[float] = []
    try:
        if not wait_until(client.available, 30.0):
            raise RuntimeError("the parameter server was never found")
        for value in range(calls):
            client.want({"max_particles": 1000 + value})
            started = time.monotonic()
            confirmed = False
            while time.monotonic() - started < 10.0 and not confirmed:
                confirmed = any(r.outcome is Outcome.SET for r in client.service(time.monotonic()))
                time.sleep(0.0002)
            if not confirmed or server.values["max_particles"] != 1000 + value:
                raise RuntimeError(f"call {value} was not confirmed")
            times.append(time.monotonic() - started)
    finally:
        stop.set()
        thread.join(timeout=5)
        client.close()
        server.close()
        agent.close()
        robot.close()
    return statistics.median(times)


def run() -> list[dict[str, Any]]:
    results: list[dict[str, Any]] = []
    scan = LaserScan(1.0, -math.pi, math.pi / 180, np.linspace(0.2, 7.0, 360), 0.12, 8.0)
    scan_bytes = convert.laser_scan_msg(scan, "base_scan").serialize()
    if len(msgs.LaserScan.deserialize(scan_bytes).ranges) != 360:
        raise RuntimeError("the scan did not decode")
    results.append(
        {
            "name": "decode sensor_msgs/LaserScan, 360 beams",
            "value": 1e3 * per_call_s(lambda: msgs.LaserScan.deserialize(scan_bytes), 500),
            "unit": "ms",
            "target": "<= 0.5",
            "note": "Cyclone DDS Python types; CPU time",
        }
    )
    rng = np.random.default_rng(0)
    cloud = ParticleCloud(
        0.0, rng.normal(size=2000), rng.normal(size=2000), rng.normal(size=2000), np.full(2000, 5e-4)
    )
    cloud_bytes = convert.particle_cloud_bytes(cloud)
    if len(convert.particle_cloud_input(cloud_bytes, 0.0).x_m) != 2000:
        raise RuntimeError("the particle cloud did not decode")
    results.append(
        {
            "name": "decode nav2_msgs/ParticleCloud, 2,000 particles (numpy)",
            "value": 1e3 * per_call_s(lambda: convert.particle_cloud_input(cloud_bytes, 0.0), 200),
            "unit": "ms",
            "target": "<= 1",
            "note": "one numpy view of the records; CPU time",
        }
    )
    results.append(
        {
            "name": "decode nav2_msgs/ParticleCloud, 2,000 particles (Cyclone's decoder)",
            "value": 1e3 * per_call_s(lambda: msgs.ParticleCloud.deserialize(cloud_bytes), 3),
            "unit": "ms",
            "note": "for comparison: why particles take the numpy path; CPU time",
        }
    )
    lock = DomainLock.free(FIRST_BENCH_DOMAIN, "wait for the ROS 2 tests to finish")
    try:
        config = DdsConfig.loopback(lock.domain)
        delays = sorted(latency(config))
        results.append(
            {
                "name": "scan latency between two processes, median",
                "value": 1e3 * statistics.median(delays),
                "unit": "ms",
                "note": f"{len(delays)} scans at 50 Hz, write to take, 127.0.0.1; wall time",
            }
        )
        results.append(
            {
                "name": "scan latency between two processes, 95th percentile",
                "value": 1e3 * delays[int(0.95 * (len(delays) - 1))],
                "unit": "ms",
                "note": "wall time (a loaded machine shows here)",
            }
        )
        results.append(
            {
                "name": "SetParameters round trip (want to confirmed), median",
                "value": 1e3 * round_trip_s(config),
                "unit": "ms",
                "note": "20 calls, client and server in one process, 127.0.0.1; wall time",
            }
        )
    finally:
        lock.close()
    return results


if __name__ == "__main__":
    for row in run():
        print(row)

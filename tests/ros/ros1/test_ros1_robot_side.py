"""The robot's side of the ROS 1 wire (pnav.ros.ros1.robot, what the virtual robot puts on the graph):
rosbag record (roscpp's recorder) records its topics and the bag opens with rosbags with the right types
and values; pnav's ros1 inputs read it and set its dynamic_reconfigure parameters, the loop closed
through ROS."""

from __future__ import annotations

import json
import signal
import xmlrpc.client
from pathlib import Path

import numpy as np
from ros1_graph import RosGraph, wait_until

from pnav.agent.bag_inputs import BagInputs

WAIT_S = 30.0
TOPICS = [
    "/scan",
    "/odom",
    "/tf",
    "/particlecloud",
    "/move_base/NavfnROS/plan",
    "/move_base/DWAPlannerROS/local_plan",
    "/map",
]


def subscribed(graph: RosGraph, topic: str, node_prefix: str) -> bool:
    _, _, (_, subscribers, _) = xmlrpc.client.ServerProxy(graph.uri).getSystemState("/pnav_test")
    return any(name == topic and any(n.startswith(node_prefix) for n in nodes) for name, nodes in subscribers)


def test_rosbag_records_the_robot_side_and_rosbags_reads_it(ros_graph: RosGraph, tmp_path: Path) -> None:
    """GIVEN rosbag record on the robot's topics WHEN the robot side publishes 50 cycles at 10 Hz and
    rosbag is stopped with SIGINT THEN rosbags opens the bag, every topic has its ROS 1 type, the scans
    and odometry read back through pnav's bag reader with the values the robot sent."""
    bag = tmp_path / "robot.bag"
    recorder = ros_graph.spawn(ros_graph.tool("rosbag", "record", "-O", str(bag), *TOPICS))
    wait_until(
        lambda: all(subscribed(ros_graph, t, "/record") for t in TOPICS), WAIT_S, "rosbag to subscribe"
    )
    roles = "scan,odom,tf,particles,global_plan,local_plan,map"
    robot = ros_graph.ready_peer("robot_side_peer.py", "10", "50", roles)  # starts once rosbag is connected
    robot.wait_line(lambda line: '"done"' in line, WAIT_S * 2, "the robot's 50 cycles")
    assert recorder.stop(signal.SIGINT) == 0  # SIGINT to its own session: rosbag closes the bag and exits
    assert bag.exists() and not bag.with_suffix(".bag.active").exists()

    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert types == {
        "/scan": "sensor_msgs/msg/LaserScan",
        "/odom": "nav_msgs/msg/Odometry",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/particlecloud": "geometry_msgs/msg/PoseArray",
        "/move_base/NavfnROS/plan": "nav_msgs/msg/Path",
        "/move_base/DWAPlannerROS/local_plan": "nav_msgs/msg/Path",
        "/map": "nav_msgs/msg/OccupancyGrid",
    }
    assert counts["/map"] == 1 and counts["/scan"] == counts["/odom"] == counts["/particlecloud"] == 50

    with BagInputs(bag) as inputs:
        messages = [m for m in inputs.messages() if m.role in ("scan", "odom")]
    scans = [m.value for m in messages if m.role == "scan"]
    odometry = [m.value for m in messages if m.role == "odom"]
    assert len(scans) == 50 and len(scans[0].ranges_m) == 360
    assert np.allclose(scans[0].ranges_m, 2.0, atol=1e-6)
    assert np.allclose(scans[-1].ranges_m, 2.0 - 0.01 * 49, atol=1e-6)
    assert np.isclose(odometry[-1].pose.x_m, 0.2 * 49 * 0.1) and odometry[-1].twist.linear_x_m_s == 0.2


def test_the_loop_closes_through_ros(ros_graph: RosGraph) -> None:
    """GIVEN the robot side and pnav's ros1 inputs on one graph WHEN the robot publishes and pnav applies
    settings THEN pnav's events carry the robot's values (particles, plans, the map, the waypoint loop,
    camera frames, the person as a disc of person_radius), and the robot's amcl and move_base servers take
    max_particles 800 and controller_frequency 30, and its detector gets yolo_wait 150."""
    robot = ros_graph.ready_peer("robot_side_peer.py", "10", "100")
    node = ros_graph.inputs_node()
    wait_until(
        lambda: [r for r in node.json_lines() if r.get("event") == "ParticleCloud"], WAIT_S, "particles"
    )
    node.send({"op": "apply", "max_particles": 800, "controller_frequency_hz": 30, "yolo_wait_ms": 150})

    def taken() -> list[dict[str, object]]:
        return [json.loads(line) for line in robot.stdout() if line.startswith("{")]

    wait_until(
        lambda: any(r.get("settings") == "amcl" and r["config"]["max_particles"] == 800 for r in taken()),  # type: ignore[index]
        WAIT_S,
        "amcl's server to take 800 particles",
    )
    wait_until(
        lambda: any(
            r.get("settings") == "move_base" and r["config"]["controller_frequency"] == 30.0  # type: ignore[index]
            for r in taken()
        ),
        WAIT_S,
        "move_base's server to take 30 Hz",
    )
    wait_until(lambda: {"yolo_wait": 150} in taken(), WAIT_S, "the detector to get yolo_wait")
    for event in ("Plan", "MapUpdate", "Goals", "CameraFrame", "Detections"):
        wait_until(
            lambda event=event: [r for r in node.json_lines() if r.get("event") == event],  # type: ignore[misc]
            WAIT_S,
            f"a {event} event",
        )
    wait_until(
        lambda: {r["kind"] for r in node.json_lines() if r.get("event") == "Plan"} == {"global", "local"},
        WAIT_S,
        "both plans",
    )
    cloud = [r for r in node.json_lines() if r.get("event") == "ParticleCloud"][-1]
    assert cloud["x_m_len"] == 3 and np.isclose(cloud["x_m"][1] - cloud["x_m"][0], 0.05)
    plans = {r["kind"] for r in node.json_lines() if r.get("event") == "Plan"}
    assert plans == {"global", "local"}
    (grid,) = [r["map"] for r in node.json_lines() if r.get("event") == "MapUpdate"]
    assert grid["occupied"]["shape"] == [40, 60] and np.isclose(
        grid["resolution_m"], 0.05
    )  # float32 on the wire
    assert (grid["origin_x_m"], grid["origin_y_m"]) == (-1.0, -1.0)
    (goals,) = [r for r in node.json_lines() if r.get("event") == "Goals"]
    assert [(w["x_m"], w["y_m"]) for w in goals["waypoints"]] == [(2.0, 0.0), (2.0, 1.5), (0.0, 1.5)]
    assert goals["loop"] is True
    assert [r for r in node.json_lines() if r.get("event") == "CameraFrame"]
    person = [r for r in node.json_lines() if r.get("event") == "Detections"][-1]["people"]
    assert len(person) == 1 and person[0][1:] == [0.5, 0.3]

"""The roscore vanishes and returns: pnav's node goes on with the connections it has, notices the loss,
and when a master answers again at the address it registers everything again and writes its parameters
back, so that tools started after the restart find its topics and parameters, and the stack's parameters
are set again."""

from __future__ import annotations

from typing import Any

from ros1_graph import Process, RosGraph, wait_until

WAIT_S = 30.0


def state(node: Process) -> dict[str, Any]:
    before = len([record for record in node.json_lines() if "state" in record])
    node.send({"op": "state"})
    wait_until(
        lambda: len([r for r in node.json_lines() if "state" in r]) > before, WAIT_S, "the node's state"
    )
    return [record for record in node.json_lines() if "state" in record][-1]


def odometry(node: Process) -> int:
    return len([record for record in node.json_lines() if record.get("event") == "Odometry"])


def test_the_master_vanishes_and_returns(ros_graph: RosGraph) -> None:
    """GIVEN pnav's node connected to a robot WHEN the roscore stops THEN the node says the master is gone,
    keeps receiving the robot's odometry over the connection it has, and cannot set amcl's parameters;
    WHEN a roscore starts again on the port THEN the node registers again: a new rostopic finds its latched
    /yolo_wait, rosparam reads /pnav/yolo_wait again, and amcl's server (started after) gets max_particles."""
    node = ros_graph.inputs_node("retry=0.5")
    robot = ros_graph.ready_peer("robot_peer.py")
    node.send({"op": "apply", "yolo_wait_ms": 80, "max_particles": 1200})
    robot.send(
        {"role": "odom", "topic": "/odom", "stamp_offset_s": 0.0, "pose": [0, 0, 0], "twist": [0, 0, 0]}
    )
    wait_until(lambda: odometry(node) == 1, WAIT_S, "the first odometry")
    wait_until(
        lambda: ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/yolo_wait")).stdout.strip() == "80",
        WAIT_S,
        "/pnav/yolo_wait",
    )

    ros_graph.stop_master()
    wait_until(lambda: not state(node)["master_online"], WAIT_S, "the node to notice the master is gone")
    robot.send(
        {"role": "odom", "topic": "/odom", "stamp_offset_s": 0.0, "pose": [1, 0, 0], "twist": [0, 0, 0]}
    )
    wait_until(lambda: odometry(node) == 2, WAIT_S, "odometry while the master is away")
    assert "the ROS master at" in node.stderr() and "is gone" in node.stderr()
    away = state(node)["state"]["amcl"]["max_particles"]
    assert not away["settled"] and ("cannot be reached" in away["error"] or "not offered" in away["error"])

    ros_graph.start_master()
    wait_until(lambda: state(node)["master_returns"] == 1, WAIT_S, "the node to register again")
    assert "is back" in node.stderr()
    assert "/yolo_wait" in ros_graph.published_topics()
    echoed = ros_graph.run(ros_graph.tool("rostopic", "echo", "-n", "1", "/yolo_wait"), timeout_s=WAIT_S)
    assert "data: 80" in echoed.stdout, echoed.stderr
    wait_until(
        lambda: ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/yolo_wait")).stdout.strip() == "80",
        WAIT_S,
        "/pnav/yolo_wait written back",
    )
    ros_graph.ready_peer("reconfigure_server.py")
    wait_until(
        lambda: state(node)["state"]["amcl"]["max_particles"]["confirmed"] == 1200, WAIT_S, "amcl to get 1200"
    )
    robot.send(
        {"role": "odom", "topic": "/odom", "stamp_offset_s": 0.0, "pose": [2, 0, 0], "twist": [0, 0, 0]}
    )
    wait_until(lambda: odometry(node) == 3, WAIT_S, "odometry after the restart")

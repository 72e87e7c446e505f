"""pnav's ros1 RobotInputs on a private roscore: the stack's topics become typed inputs stamped on the
agent's clock; a topic of the wrong type (published by rostopic) is one line naming both types; messages
out of order are dropped and stamps from the future taken as now, each counted."""

from __future__ import annotations

from typing import Any

from ros1_graph import Process, RosGraph, wait_until

WAIT_S = 30.0


def events(node: Process, kind: str) -> list[dict[str, Any]]:
    return [record for record in node.json_lines() if record.get("event") == kind]


def state(node: Process) -> dict[str, Any]:
    before = len([record for record in node.json_lines() if "state" in record])
    node.send({"op": "state"})
    wait_until(
        lambda: len([r for r in node.json_lines() if "state" in r]) > before, WAIT_S, "the node's state"
    )
    return [record for record in node.json_lines() if "state" in record][-1]


def test_stack_topics_become_typed_inputs(ros_graph: RosGraph) -> None:
    """GIVEN pnav's ros1 inputs and a robot publishing the TurtleBot3 stack's topics WHEN a scan, odometry,
    particles, both plans and a bare Twist arrive THEN each is one typed event with the message's values,
    stamped its header's age before it arrived (a Twist: when it arrived)."""
    node = ros_graph.inputs_node()
    robot = ros_graph.ready_peer("robot_peer.py")
    robot.send(
        {
            "role": "scan",
            "topic": "/scan",
            "stamp_offset_s": -0.5,
            "ranges_m": [1.0, 2.5, 4.0],
            "angle_increment_rad": 0.25,
        }
    )
    robot.send(
        {
            "role": "odom",
            "topic": "/odom",
            "stamp_offset_s": 0.0,
            "pose": [1.0, -2.0, 0.5],
            "twist": [0.2, 0.0, 0.1],
        }
    )
    robot.send(
        {
            "role": "particles",
            "topic": "/particlecloud",
            "stamp_offset_s": 0.0,
            "poses": [[1.0, 1.0, 0.0], [1.2, 0.8, 0.1], [0.8, 1.1, -0.1]],
        }
    )
    robot.send(
        {
            "role": "path",
            "topic": "/move_base/NavfnROS/plan",
            "stamp_offset_s": 0.0,
            "x_m": [0.0, 3.0, 3.0],
            "y_m": [0.0, 0.0, 4.0],
        }
    )
    robot.send(
        {
            "role": "path",
            "topic": "/move_base/DWAPlannerROS/local_plan",
            "stamp_offset_s": 0.0,
            "x_m": [0.0, 0.5],
            "y_m": [0.0, 0.0],
        }
    )
    robot.send({"role": "twist", "topic": "/cmd_vel", "stamp_offset_s": None, "twist": [0.3, 0.0, -0.2]})
    wait_until(
        lambda: len(events(node, "Plan")) == 2 and events(node, "VelocityCommand"), WAIT_S, "six events"
    )

    (scan,) = events(node, "LaserScan")
    assert scan["ranges_m"] == [1.0, 2.5, 4.0] and scan["angle_increment_rad"] == 0.25
    assert scan["age_s"] >= 0.5  # the header said half a second before it was sent
    (odom,) = events(node, "Odometry")
    assert odom["pose"]["x_m"] == 1.0 and odom["pose"]["y_m"] == -2.0
    assert abs(odom["pose"]["yaw_rad"] - 0.5) < 1e-9
    assert odom["twist"]["linear_x_m_s"] == 0.2 and odom["twist"]["angular_z_rad_s"] == 0.1
    (cloud,) = events(node, "ParticleCloud")
    assert cloud["x_m"] == [1.0, 1.2, 0.8] and cloud["y_m"] == [1.0, 0.8, 1.1]
    assert cloud["weights"] is None
    plans = {plan["kind"]: plan for plan in events(node, "Plan")}
    assert plans["global"]["x_m"] == [0.0, 3.0, 3.0] and plans["global"]["y_m"] == [0.0, 0.0, 4.0]
    assert plans["local"]["x_m_len"] == 2
    (command,) = events(node, "VelocityCommand")
    assert command["twist"] == {"linear_x_m_s": 0.3, "linear_y_m_s": 0.0, "angular_z_rad_s": -0.2}
    assert 0.0 <= command["age_s"] < 5.0


def test_a_topic_of_the_wrong_type_is_one_line_naming_both_types(ros_graph: RosGraph) -> None:
    """GIVEN pnav's ros1 inputs WHEN rostopic publishes a std_msgs/String on /scan THEN poll() raises one
    line naming /scan, std_msgs/String and sensor_msgs/LaserScan, once; the node goes on reading."""
    node = ros_graph.inputs_node()
    talker = ros_graph.spawn(
        ros_graph.tool("rostopic", "pub", "-r", "5", "/scan", "std_msgs/String", "data: hi")
    )
    line = node.wait_line(lambda text: '"error"' in text, WAIT_S, "the wrong-type error")
    talker.stop()
    error = [record["error"] for record in node.json_lines() if "error" in record]
    assert len(error) == 1 and "\n" not in error[0]
    assert "/scan carries std_msgs/String" in error[0] and "sensor_msgs/LaserScan" in error[0], line
    assert "--inputs ros1:scan=TOPIC" in error[0]
    counters = state(node)["counters"]["scan"]
    assert counters["wrong_type"] >= 1 and events(node, "LaserScan") == []
    robot = ros_graph.ready_peer("robot_peer.py")
    robot.send(
        {"role": "odom", "topic": "/odom", "stamp_offset_s": 0.0, "pose": [0, 0, 0], "twist": [0, 0, 0]}
    )
    wait_until(lambda: events(node, "Odometry"), WAIT_S, "odometry after the wrong-typed scan")


def test_out_of_order_messages_are_dropped_and_future_stamps_taken_as_now(ros_graph: RosGraph) -> None:
    """GIVEN pnav's ros1 inputs WHEN odometry arrives stamped t-0.2, then t-1.0 (older than the last), then
    an hour ahead, then t THEN the older one is dropped, the future one is stamped as it arrived, each is
    counted."""
    node = ros_graph.inputs_node()
    robot = ros_graph.ready_peer("robot_peer.py")
    for offset_s, x_m in ((-0.2, 1.0), (-1.0, 2.0), (3600.0, 3.0), (0.0, 4.0)):
        robot.send(
            {
                "role": "odom",
                "topic": "/odom",
                "stamp_offset_s": offset_s,
                "pose": [x_m, 0.0, 0.0],
                "twist": [0.0, 0.0, 0.0],
            }
        )
    wait_until(lambda: len([line for line in robot.stdout() if "published" in line]) == 4, WAIT_S, "4 sent")
    counters = wait_until(
        lambda: (c := state(node)["counters"]["odom"])["received"] == 4 and c, WAIT_S, "4 odometry received"
    )
    assert counters["out_of_order"] == 1 and counters["future_stamps"] == 1
    wait_until(lambda: len(events(node, "Odometry")) == 3, WAIT_S, "3 odometry events")
    odometry = events(node, "Odometry")
    by_x = {record["pose"]["x_m"]: record for record in odometry}
    assert sorted(by_x) == [1.0, 3.0, 4.0]  # the one stamped before its predecessor is gone
    assert by_x[1.0]["age_s"] >= 0.2
    assert by_x[3.0]["age_s"] < 60.0  # an hour ahead, taken as when it arrived
    assert "out of order" in node.stderr() and "in the future" in node.stderr()

"""The paper's parameters on the ROS 1 graph, seen by ROS's own tools: rostopic lists them with their
std_msgs types, echoes their values, and measures the rate pnav publishes them at; rosparam reads them
from the parameter server under /pnav."""

from __future__ import annotations

import re

from ros1_graph import RosGraph, wait_until

WAIT_S = 30.0
RATE_HZ = 10.0


def test_rostopic_sees_the_paper_topics_at_their_rate(ros_graph: RosGraph) -> None:
    """GIVEN pnav's node publishing the monitors at 10 Hz WHEN rostopic hz, echo and type look at them
    THEN the types are std_msgs', the values are pnav's, the rate is 10 Hz, and rosparam reads the paper's
    parameters under /pnav."""
    node = ros_graph.inputs_node()
    values = {
        "fov_overlap": 0.75,
        "amcl_confidence": 42.5,
        "dwa_status": "RUNNING",
        "time_to_collision": 3.25,
        "ttc_window": 1.5,
    }
    node.send({"op": "stream", "values": values, "rate_hz": RATE_HZ, "count": int(RATE_HZ * 60)})
    topics = wait_until(
        lambda: (t := ros_graph.published_topics()).get("/time_to_collision") and t, WAIT_S, "pnav's topics"
    )
    assert topics["/fov_overlap"] == "std_msgs/Float32"
    assert topics["/amcl_confidence"] == "std_msgs/Float32"
    assert topics["/dwa_status"] == "std_msgs/String"
    assert topics["/yolo_wait"] == "std_msgs/Int32"
    assert topics["/pnav/mode"] == "std_msgs/String"

    echo = ros_graph.run(ros_graph.tool("rostopic", "echo", "-n", "1", "/fov_overlap"), timeout_s=WAIT_S)
    assert "data: 0.75" in echo.stdout, echo.stderr
    echo = ros_graph.run(ros_graph.tool("rostopic", "echo", "-n", "1", "/dwa_status"), timeout_s=WAIT_S)
    assert 'data: "RUNNING"' in echo.stdout, echo.stderr

    hz = ros_graph.spawn(ros_graph.tool("rostopic", "hz", "-w", "20", "/time_to_collision"))
    rates: list[float] = []

    def two_full_windows() -> bool:
        rates[:] = [float(m) for m in re.findall(r"average rate: ([0-9.]+)", "\n".join(hz.stdout()))]
        return len(rates) >= 3

    wait_until(two_full_windows, WAIT_S, "rostopic hz to measure /time_to_collision")
    hz.stop()
    assert abs(rates[-1] - RATE_HZ) < 0.15 * RATE_HZ, rates

    assert ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/fov_overlap")).stdout.strip() == "0.75"
    assert ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/dwa_status")).stdout.strip() == "RUNNING"
    assert (
        ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/time_to_collision")).stdout.strip() == "3.25"
    )


def test_an_infinite_time_to_collision_reaches_the_topic_and_the_parameter(ros_graph: RosGraph) -> None:
    """GIVEN nothing within the TTC horizon (inf) WHEN pnav publishes it THEN rostopic echo and rosparam get
    show inf (rosparam in YAML: .inf; the paper's range is [0, inf))."""
    node = ros_graph.inputs_node()
    node.send({"op": "stream", "values": {"time_to_collision": float("inf")}, "rate_hz": 5.0, "count": 100})
    echo = ros_graph.run(
        ros_graph.tool("rostopic", "echo", "-n", "1", "/time_to_collision"), timeout_s=WAIT_S
    )
    assert "data: inf" in echo.stdout, echo.stderr

    def parameter() -> str:
        return ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/time_to_collision")).stdout.strip()

    wait_until(lambda: parameter() == ".inf", WAIT_S, "/pnav/time_to_collision = .inf (YAML's infinity)")

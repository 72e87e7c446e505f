"""pnav sets amcl's and move_base's parameters through dynamic_reconfigure (servers: dynamic_reconfigure's
own Server with the parameters of AMCL.cfg and MoveBase.cfg); dynamic_reconfigure's own client and
rosparam read back what it set; a set_parameters service that never answers is given up and retried,
never reported done; the paper's parameters are on the parameter server."""

from __future__ import annotations

import json
from typing import Any

from ros1_graph import ROS_PYTHON, Process, RosGraph, wait_until

WAIT_S = 30.0


def state(node: Process) -> dict[str, Any]:
    before = len([record for record in node.json_lines() if "state" in record])
    node.send({"op": "state"})
    wait_until(
        lambda: len([r for r in node.json_lines() if "state" in r]) > before, WAIT_S, "the node's state"
    )
    return [record for record in node.json_lines() if "state" in record][-1]


def read_back(graph: RosGraph, server: str) -> dict[str, Any]:
    """The server's configuration as dynamic_reconfigure's own client reads it."""
    reader = graph.peer("reconfigure_reader.py", server, python=ROS_PYTHON)
    line = reader.wait_line(lambda text: text.startswith("{"), WAIT_S, f"{server}'s configuration")
    reader.stop()
    return dict(json.loads(line))


def settled(node: Process, server: str, name: str) -> dict[str, Any] | None:
    found = state(node)["state"].get(server, {}).get(name)
    return found if found and found["settled"] else None


def test_agent_sets_amcl_and_move_base_and_their_own_tools_read_it_back(ros_graph: RosGraph) -> None:
    """GIVEN amcl's and move_base's dynamic_reconfigure servers WHEN pnav applies max_particles 2000,
    controller_frequency 10 Hz, 500 beams and yolo_wait 120 ms THEN dynamic_reconfigure's client reads
    2000 and 10.0 back, rosparam gets them from the servers' namespaces, the beams are reported as the 100
    amcl clamps them to (never as 500), and /pnav/yolo_wait is 120."""
    servers = ros_graph.ready_peer("reconfigure_server.py")
    node = ros_graph.inputs_node()
    node.send(
        {
            "op": "apply",
            "max_particles": 2000,
            "controller_frequency_hz": 10,
            "amcl_beams": 500,
            "yolo_wait_ms": 120,
        }
    )
    wait_until(lambda: settled(node, "amcl", "max_particles"), WAIT_S, "amcl to confirm max_particles")
    wait_until(lambda: settled(node, "move_base", "controller_frequency"), WAIT_S, "move_base to confirm")
    beams = wait_until(
        lambda: (b := state(node)["state"]["amcl"]["laser_max_beams"])["confirmed"] is not None and b,
        WAIT_S,
        "amcl's answer on the beams",
    )
    assert (
        beams["confirmed"] == 100 and not beams["settled"] and "holds laser_max_beams = 100" in beams["error"]
    )

    amcl = read_back(ros_graph, "/amcl")
    assert amcl["max_particles"] == 2000 and amcl["laser_max_beams"] == 100
    assert read_back(ros_graph, "/move_base")["controller_frequency"] == 10.0
    assert ros_graph.run(ros_graph.tool("rosparam", "get", "/amcl/max_particles")).stdout.strip() == "2000"
    assert (
        ros_graph.run(ros_graph.tool("rosparam", "get", "/move_base/controller_frequency")).stdout.strip()
        == "10.0"
    )
    wait_until(
        lambda: ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/yolo_wait")).stdout.strip() == "120",
        WAIT_S,
        "/pnav/yolo_wait on the parameter server",
    )
    echoed = ros_graph.run(ros_graph.tool("rostopic", "echo", "-n", "1", "/yolo_wait"), timeout_s=WAIT_S)
    assert "data: 120" in echoed.stdout  # latched: a late subscriber gets the current value
    taken = [json.loads(line) for line in servers.stdout() if '"node"' in line]
    assert {
        "node": "/amcl",
        "config": {"min_particles": 100, "max_particles": 2000, "laser_max_beams": 100},
    } in taken


def test_a_service_that_never_answers_is_given_up_and_retried(ros_graph: RosGraph) -> None:
    """GIVEN a /amcl/set_parameters service that takes calls and never answers WHEN pnav applies
    max_particles THEN apply() returns at once, the call is given up after the timeout and retried,
    never reported set; WHEN amcl's real server replaces it THEN the retry sets it."""
    hung = ros_graph.ready_peer("reconfigure_server.py", "hang")
    node = ros_graph.inputs_node("param_timeout=2,retry=0.5")
    node.send({"op": "apply", "max_particles": 1500})
    applied = json.loads(node.wait_line(lambda text: '"applied"' in text, WAIT_S, "apply() to return"))
    assert applied["applied"] is False
    assert applied["apply_s"] < 1.0  # it only queued the call; the call itself takes 2 s to give up
    hung.wait_line(lambda text: "hung_call" in text, WAIT_S, "the call to reach the hung service")
    failed = wait_until(
        lambda: (s := state(node))["calls"]["amcl"] >= 2 and s["state"]["amcl"]["max_particles"],
        WAIT_S,
        "a second attempt",
    )
    assert failed["confirmed"] is None and not failed["settled"]
    assert "did not answer within 2 s" in failed["error"]
    assert "did not answer within 2 s; retrying" in node.stderr()
    hung.send_signal(2)
    hung.stop()
    ros_graph.ready_peer("reconfigure_server.py")
    done = wait_until(lambda: settled(node, "amcl", "max_particles"), WAIT_S, "the retry to reach amcl")
    assert done["confirmed"] == 1500
    assert read_back(ros_graph, "/amcl")["max_particles"] == 1500

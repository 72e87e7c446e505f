"""The ROS 1 set-up and the host without it: make setup's venv sees Debian's rospy beside the pip packages,
the host imports pnav.ros.ros1 without importing rospy, and asking for ROS 1 where rospy is absent is one
line naming the fix. The `ros1:OPTIONS` spec."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from ros1_graph import PEERS, free_port, ros1_installable, ros1_missing

from pnav.errors import PnavError
from pnav.ros.ros1.names import INPUT_ROLES, Ros1Options


def test_the_venv_sees_rospy_and_the_pip_packages() -> None:
    """GIVEN make setup's venv WHEN it imports Debian's rospy, rosbag and dynamic_reconfigure and the pip
    packages rosbags and numpy THEN all import, the pip ones from the venv."""
    if not ros1_installable():
        pytest.skip("this machine's package manager offers no ROS 1 (Debian's python3-rospy)")
    code = (
        "import rospy, rosbag, dynamic_reconfigure.server, sensor_msgs.msg, nav_msgs.msg, rosbags, numpy; "
        "print(rospy.__file__); print(numpy.__file__)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=60
    )
    assert result.returncode == 0, result.stderr
    rospy_file, numpy_file = result.stdout.split()
    assert rospy_file.startswith("/usr/lib/python3/dist-packages/")
    assert numpy_file.startswith(sys.prefix)


REPO = Path(__file__).resolve().parents[3]
# What pnav's ROS 1 side imports or runs: rospy, rosbag, dynamic_reconfigure, roscore and the tools.
ROS1_DEBIAN_PACKAGES = {
    "python3-rospy",
    "python3-rosbag",
    "python3-dynamic-reconfigure",
    "python3-roslaunch",
    "python3-rostopic",
    "python3-rosparam",
    "python3-sensor-msgs",
    "python3-nav-msgs",
}


def test_make_setup_installs_the_ros1_packages() -> None:
    """GIVEN the Makefile WHEN make expands the list of Debian packages setup installs THEN every ROS 1
    package is in it (defined after the list, a := list once expanded to nothing here, and a fresh
    machine got no roscore)."""
    result = subprocess.run(
        ["make", "-s", "-C", str(REPO), "-f", "Makefile", "-f", "-", "print-apt-packages"],
        input="print-apt-packages:\n\t@echo $(APT_PACKAGES)\n",
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert set(result.stdout.split()) >= ROS1_DEBIAN_PACKAGES, result.stdout


def test_host_imports_without_rospy_and_says_how_to_get_it() -> None:
    """GIVEN a process where rospy cannot be imported WHEN it imports every pnav.ros.ros1 module and then
    opens the ros1 inputs THEN the imports work without loading rospy and open() fails with one line
    naming make setup."""
    code = """
import sys
for name in ("rospy", "genpy", "std_msgs", "dynamic_reconfigure"):
    sys.modules[name] = None  # import fails as if absent
import pnav.ros, pnav.ros.ros1, pnav.ros.ros1.names, pnav.ros.ros1.node, pnav.ros.ros1.convert
import pnav.ros.ros1.reconfigure, pnav.ros.ros1.outputs, pnav.ros.ros1.inputs
from pnav.errors import PnavError
from pnav.ros.ros1.inputs import Ros1Inputs
try:
    Ros1Inputs().open()
except PnavError as error:
    print(error)
"""
    env = {"PATH": "/usr/bin:/bin", "ROS_MASTER_URI": "http://127.0.0.1:9"}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=60, env=env
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    assert "ROS 1 is not importable here: rospy" in lines[0]
    assert "make setup" in lines[0]


def test_options_default_to_the_turtlebot3_stack_and_rename_any_topic() -> None:
    """GIVEN the ros1 options WHEN empty THEN the TurtleBot3 navigation topics; WHEN a role is named THEN
    that topic, and an empty value turns the role off."""
    defaults = Ros1Options.parse("")
    assert defaults.topics["global_plan"] == "/move_base/NavfnROS/plan"
    assert defaults.topics["local_plan"] == "/move_base/DWAPlannerROS/local_plan"
    assert defaults.topics["particles"] == "/particlecloud"
    assert defaults.servers == {"amcl": "/amcl", "move_base": "/move_base"}
    assert defaults.paper_topic("time_to_collision") == "/time_to_collision"
    assert defaults.parameter("yolo_wait") == "/pnav/yolo_wait"
    options = Ros1Options.parse(
        "global_plan=/move_base/GlobalPlanner/plan, camera=, node=pnav_b, param_timeout=3"
    )
    assert options.topics["global_plan"] == "/move_base/GlobalPlanner/plan"
    assert options.topics["camera"] == ""
    assert options.node_name == "pnav_b" and options.param_timeout_s == 3.0
    assert options.pnav_topic("mode") == "/pnav_b/mode"
    assert set(options.topics) == set(INPUT_ROLES)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("scan", "has no '='"),
        ("colour=red", "unknown ros1 option 'colour'"),
        ("scan=scan", "is not a global topic name"),
        ("param_timeout=-1", "is not a positive number"),
        ("loop=maybe", "is not a boolean"),
    ],
)
def test_bad_options_are_one_line_errors(text: str, problem: str) -> None:
    """GIVEN a malformed ros1 option WHEN parsed THEN a PnavError naming it and the fix."""
    with pytest.raises(PnavError, match=problem) as error:
        Ros1Options.parse(text)
    assert "\n" not in str(error.value) and error.value.fix


def test_no_master_is_one_line_naming_the_address(tmp_path: Path) -> None:
    """GIVEN no master at ROS_MASTER_URI WHEN pnav's ros1 inputs open THEN one line names the address,
    ROS_MASTER_URI and roscore, within master_wait."""
    missing = ros1_missing()
    if missing:
        pytest.skip(missing)
    uri = f"http://127.0.0.1:{free_port()}"
    env = {**os.environ, "ROS_MASTER_URI": uri, "ROS_IP": "127.0.0.1", "ROS_HOME": str(tmp_path)}
    result = subprocess.run(
        [sys.executable, str(PEERS / "pnav_inputs_node.py"), "master_wait=0.5"],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
        env=env,
        stdin=subprocess.DEVNULL,
    )
    assert result.returncode == 2
    (line,) = [json.loads(text)["open_error"] for text in result.stdout.splitlines() if "open_error" in text]
    assert f"no ROS master answers at {uri} (ROS_MASTER_URI) within 0.5 s" in line
    assert "start roscore" in line and "\n" not in line

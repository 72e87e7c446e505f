"""pnav as a ROS 1 node (the paper's stack: amcl, move_base, darknet_ros; JetPack 5 robots), on rospy.

`Ros1Inputs` (inputs.py) is the `ros1` source of the agent's RobotInputs: it subscribes to the stack's
topics, turns each message into a pnav.agent.types input stamped on the agent's clock, sets amcl's and
move_base's parameters through dynamic_reconfigure without ever blocking the agent, and publishes the
paper's parameters (outputs.py). names.py is the vocabulary (topics, types, parameters), node.py the
process's one rospy node and its master watch, reconfigure.py the dynamic_reconfigure side.

rospy is imported lazily (`ros1_module`): on a machine without ROS 1 the host imports and runs, and only
asking for ROS 1 fails, with one line that names the fix.
"""

from __future__ import annotations

import importlib
from typing import Any

from pnav.errors import PnavError

ROS1_FIX = (
    "install ROS 1 from Debian (`make setup`, or `apt-get install python3-rospy python3-dynamic-reconfigure "
    "python3-sensor-msgs python3-nav-msgs`) and run pnav with /usr/bin/python3 or a venv made with "
    "`/usr/bin/python3 -m venv --system-site-packages`"
)


def ros1_module(name: str) -> Any:
    """A ROS 1 Python module (rospy, a message package, dynamic_reconfigure), imported on first use."""
    try:
        return importlib.import_module(name)
    except ImportError as error:
        raise PnavError(f"ROS 1 is not importable here: {name} ({error})", ROS1_FIX) from error

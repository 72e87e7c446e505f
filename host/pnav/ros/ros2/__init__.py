"""ROS 2 over DDS without a ROS 2 installation: the agent as a Nav2 peer through Cyclone DDS (`cyclonedds`,
the `pnav[ros2]` extra), speaking what rmw_cyclonedds_cpp speaks.

  msgs        the message types, each defined once in the IDL layout its ROS 2 definition gives
  dds         Cyclone DDS configuration, the domain participant, ROS 2's QoS profiles and names
  convert     ROS 2 messages <-> the agent's typed inputs (pnav.agent.types)
  parameters  rcl_interfaces SetParameters / GetParameters: a retrying client and a server
  inputs      `ros2` RobotInputs source: subscriptions with Nav2's QoS, parameters through SetParameters
  outputs     the agent's monitors, decisions and rails as ROS 2 messages
  robot       the robot's side of the bus (what Nav2 and the drivers publish and serve): the virtual robot
  capture     live DDS traffic into an MCAP bag that rosbags and ROS 2 tools open

Nothing here imports cyclonedds at package import: `pnav.ros.ros2.dds.require_cyclonedds()` names the
extra to install when it is missing.
"""

from __future__ import annotations

from pnav.errors import PnavError

EXTRA_INSTALL = "pip install 'pnav[ros2]'"


def require_cyclonedds() -> None:
    """Raises the one-line error naming the extra when the cyclonedds package is not installed."""
    try:
        import cyclonedds  # noqa: F401
    except ImportError as error:
        raise PnavError(
            f"ROS 2 needs the cyclonedds package, which cannot be imported ({error})",
            f"install it with {EXTRA_INSTALL}",
        ) from None

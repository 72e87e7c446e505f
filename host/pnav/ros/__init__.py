"""pnav on a live ROS robot: the agent's inputs from the navigation stack and its outputs as the stack's own
parameters, for both generations (pnav.ros.ros1: rospy from Debian; pnav.ros.ros2: DDS). docs/ros.md.

Nothing here imports a ROS client library at import time: the host works where neither is installed.
"""

# The waypoints the agent drives to, in the map frame, in order; loop: start again after the last.
std_msgs/Header header
geometry_msgs/Pose[] waypoints
bool loop

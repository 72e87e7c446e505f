# Something the agent did or met: started, stopped, goal_reached, link_lost, board_connected, drive_fault,
# drives_reset, dvfs_error, command_rejected, inputs_error ... (kind), in one line (text).
std_msgs/Header header
string kind
string text

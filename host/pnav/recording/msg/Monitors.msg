# The agent's monitors at one LiDAR scan (the collision predictor's rate), with the newest value of the
# others. header.stamp: the scan's time. inf: no contact within ttc_horizon_s; NaN: no value yet.
std_msgs/Header header
# Time to collision keeping the current twist, and the worst case over the dynamic window (the coordinator's
# t_c, divided by the drives' V_max).
float32 ttc_s
float32 ttc_window_s
float32 ttc_horizon_s
# The robot's speed the TTC used (m/s).
float32 speed_m_s
# FOV overlap of the last two camera frames (0..1) and the particle confidence ratio (1/m^2).
float32 fov_overlap
float32 confidence_ratio
# The waypoint monitor: PLANNING | RUNNING, and unknown | progress | deviation | no_progress.
string plan_status
string plan_trend

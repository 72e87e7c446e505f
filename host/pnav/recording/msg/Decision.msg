# One coordinator decision and what the agent did with it. header.stamp: the scan it was decided on.
std_msgs/Header header
# The agent's policy: default | udvfs | pnav | pnav+udvfs; the mode: power_saving | performance.
string policy
string mode
# The CPU / GPU pair the coordinator chose (MHz) and the paper's parameters.
float32 cpu_mhz
float32 gpu_mhz
uint32 yolo_wait_ms
uint32 max_particles
uint32 amcl_beams
uint32 controller_frequency_hz
float32 planner_theta
# inf: no cap. safe_time_s: s_t at the chosen pair (worst case).
float32 velocity_cap_mps
float32 safe_time_s
bool constraint_met
float32 predicted_power_w
string reason
# The clocks the DVFS policy holds after this decision (NaN: that clock is left to its governor).
float32 requested_cpu_mhz
float32 requested_gpu_mhz
# The robot's stack took the navigation settings (max_particles, amcl_beams, yolo_wait_ms, controller rate).
bool settings_accepted

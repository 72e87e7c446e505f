"""The virtual robot as its agent meets it (world, LiDAR, odometry, MCL as AMCL, camera, detector, the
virtual Jetson and the compute-latency model) and the agent's RobotInputs on it: in this process
(pnav_sim.robot.channel.SimRobotInputs) or across processes (`sim:SOCKET`: pnav_sim.robot.server serves a
robot on a Unix socket, pnav_sim.robot.remote is the agent's side).

Import the modules themselves: this package imports nothing, so that the agent's side of `sim:SOCKET`
(pnav_sim.robot.remote) loads without the simulation (no Box2D, no world)."""

"""The virtual robot world: maps and layouts, robot bodies, people, LiDAR, camera and odometry.

world = World(load_layout("turtlebot3"), load_profile("turtlebot_waffle"), seed=1)
world.set_wheel_speeds([3.0, 3.0])   # or set_motor_rpm(...) from the virtual drives
world.step(20)                       # fixed 10 ms steps on the world's own clock
scan = world.scan()                  # ranges_m along scan.angles_rad(); +inf = no return
"""

from pnav_sim.world.camera import CameraSpec
from pnav_sim.world.layouts import BUILTIN, Layout, PersonSpec, from_map, load_layout
from pnav_sim.world.lidar import LidarSpec, Scan
from pnav_sim.world.world import Odometry, World, wrap_angle

__all__ = [
    "BUILTIN",
    "CameraSpec",
    "Layout",
    "LidarSpec",
    "Odometry",
    "PersonSpec",
    "Scan",
    "World",
    "from_map",
    "load_layout",
    "wrap_angle",
]

"""The virtual robot world: maps and layouts, robot bodies, people, LiDAR, camera and odometry."""

from pnav_sim.world.layouts import BUILTIN, Layout, PersonSpec, from_map, load_layout
from pnav_sim.world.world import World, wrap_angle

__all__ = ["BUILTIN", "Layout", "PersonSpec", "World", "from_map", "load_layout", "wrap_angle"]

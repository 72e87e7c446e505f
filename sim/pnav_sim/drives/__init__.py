"""Virtual CiA 402 drives (state machine, object dictionary, PDOs, heartbeat, velocity loop, motor current)
and the virtual slcan USB-CAN adapter that puts them on a pty."""

from pnav_sim.drives.bank import DriveBank, DriveState
from pnav_sim.drives.drive import VirtualDrive
from pnav_sim.drives.rig import VirtualDriveRig
from pnav_sim.drives.slcan_adapter import VirtualSlcanAdapter

__all__ = ["DriveBank", "DriveState", "VirtualDrive", "VirtualDriveRig", "VirtualSlcanAdapter"]
